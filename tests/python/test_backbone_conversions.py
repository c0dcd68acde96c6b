"""Each family's raw outputs for known cameras and depths convert back to those cameras and
depths (1e-5), through the Python functions and through an exported TorchScript file."""
import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from g3ar.backbones import conversions  # noqa: E402
import g3ar.export  # noqa: E402

S, H, W = 4, 28, 42


def random_rotations(generator, n):
    q = torch.randn(n, 4, generator=generator, dtype=torch.float64)
    return q / q.norm(dim=1, keepdim=True)


def truth(seed=0):
    g = torch.Generator().manual_seed(seed)
    q = random_rotations(g, S)  # xyzw
    rotation = conversions.quaternion_xyzw_to_rotation(q)
    translation = torch.randn(S, 3, generator=g, dtype=torch.float64)
    cam_from_world = torch.cat([rotation, translation.unsqueeze(-1)], dim=2)
    fx = 30 + 10 * torch.rand(S, generator=g, dtype=torch.float64)
    fy = fx * (1 + 0.05 * torch.rand(S, generator=g, dtype=torch.float64))
    depth = 2 + torch.rand(S, H, W, generator=g, dtype=torch.float64)
    return q, cam_from_world, fx, fy, depth


def test_quaternion_convention_is_scalar_last():
    quarter_turn_z = torch.tensor([[0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)]], dtype=torch.float64)
    rotation = conversions.quaternion_xyzw_to_rotation(quarter_turn_z)[0]
    assert torch.allclose(rotation @ torch.tensor([1.0, 0, 0], dtype=torch.float64),
                          torch.tensor([0.0, 1, 0], dtype=torch.float64), atol=1e-12)


def test_vggt_pose_encoding_decodes_to_the_cameras():
    q, cam_from_world, fx, fy, depth = truth(1)
    fov_h = 2 * torch.atan((H / 2) / fy)
    fov_w = 2 * torch.atan((W / 2) / fx)
    pose_enc = torch.cat([cam_from_world[:, :, 3], q, fov_h[:, None], fov_w[:, None]], dim=1)
    conf = 1 + torch.exp(torch.randn(S, H, W, dtype=torch.float64))
    out = conversions.vggt_to_contract(pose_enc, depth[..., None], conf, H, W)
    assert torch.allclose(out["cam_from_world"], cam_from_world, atol=1e-10)
    assert torch.allclose(out["intrinsics"][:, 0, 0], fx, atol=1e-10)
    assert torch.allclose(out["intrinsics"][:, 1, 1], fy, atol=1e-10)
    assert (out["intrinsics"][:, 0, 2] == W / 2).all() and (out["intrinsics"][:, 1, 2] == H / 2).all()
    assert torch.equal(out["depth"], depth) and torch.equal(out["confidence"], conf)


def test_pi3_outputs_give_view0_frame_cameras_recovered_intrinsics_depth_and_probabilities():
    _, cam_from_world, fx, fy, depth = truth(2)
    cx, cy = 20.3, 13.1
    v, u = torch.meshgrid(torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64), indexing="ij")
    local = torch.stack([(u - cx)[None] / fx[:, None, None] * depth, (v - cy)[None] / fy[:, None, None] * depth,
                         depth], dim=-1)
    camera_poses = conversions.invert_rigid(cam_from_world)  # camera-to-world
    logits = torch.randn(S, H, W, 1, dtype=torch.float64)
    out = conversions.pi3_to_contract(camera_poses, local, logits)
    # The chunk frame is view 0's camera: cam_i_from_cam_0.
    world_from_first = camera_poses[0]
    expected = (cam_from_world_h(cam_from_world) @ world_from_first)[:, :3, :]
    assert torch.allclose(out["cam_from_world"], expected, atol=1e-10)
    assert torch.allclose(out["cam_from_world"][0], torch.eye(4, dtype=torch.float64)[:3], atol=1e-10)
    k = out["intrinsics"]
    assert torch.allclose(k[:, 0, 0], fx, atol=1e-6) and torch.allclose(k[:, 1, 1], fy, atol=1e-6)
    assert torch.allclose(k[:, 0, 2], torch.full((S,), cx, dtype=torch.float64), atol=1e-6)
    assert torch.allclose(k[:, 1, 2], torch.full((S,), cy, dtype=torch.float64), atol=1e-6)
    assert torch.allclose(out["depth"], depth) and torch.allclose(out["confidence"], torch.sigmoid(logits[..., 0]))


def cam_from_world_h(cam_from_world):
    h = torch.zeros(cam_from_world.shape[0], 4, 4, dtype=cam_from_world.dtype)
    h[:, :3, :] = cam_from_world
    h[:, 3, 3] = 1
    return h


def test_da3_normalisation_is_imagenet_outside_the_network():
    white = torch.ones(2, 3, 4, 5)
    normalised = conversions.da3_normalize(white)
    expected = [(1 - m) / s for m, s in zip(conversions.IMAGENET_MEAN, conversions.IMAGENET_STD)]
    for c in range(3):
        assert torch.allclose(normalised[:, c], torch.full((2, 4, 5), expected[c]))


class VGGTStandIn(torch.nn.Module):
    """Emits VGGT's raw outputs (batch first) for fixed cameras and depths, whatever the pixels."""

    def __init__(self, pose_enc, depth, conf):
        super().__init__()
        self.register_buffer("pose_enc", pose_enc)
        self.register_buffer("depth", depth)
        self.register_buffer("conf", conf)

    def forward(self, images: torch.Tensor):
        return {"pose_enc": self.pose_enc[None], "depth": self.depth[None, ..., None], "depth_conf": self.conf[None],
                "images": images[None]}


class DA3StandIn(torch.nn.Module):
    """Emits DA3's raw outputs; depth is 10 + the (normalised) red value of pixel (0, 0), so the
    test sees that the normalisation happened before the network."""

    def __init__(self, extrinsics, intrinsics):
        super().__init__()
        self.register_buffer("extrinsics", extrinsics)
        self.register_buffer("intrinsics", intrinsics)

    def forward(self, image: torch.Tensor, extrinsics: torch.Tensor = None, intrinsics: torch.Tensor = None,
                export_feat_layers=None, ref_view_strategy: str = "saddle_balanced"):
        b, n, _, h, w = image.shape
        depth = 10 + image[:, :, 0, :1, :1].expand(b, n, h, w)
        return {"extrinsics": self.extrinsics[None], "intrinsics": self.intrinsics[None], "depth": depth,
                "depth_conf": 1 + depth * 0}


@pytest.mark.parametrize("method", ["script", "trace"])
def test_exported_vggt_file_carries_the_contract_and_converts_exactly(tmp_path, method):
    q, cam_from_world, fx, fy, depth = truth(3)
    pose_enc = torch.cat([cam_from_world[:, :, 3], q, (2 * torch.atan((H / 2) / fy))[:, None],
                          (2 * torch.atan((W / 2) / fx))[:, None]], dim=1).float()
    conf = (1 + torch.rand(S, H, W)).float()
    wrapper = g3ar.export.VGGTContract(VGGTStandIn(pose_enc, depth.float(), conf))
    g3ar.export.export(wrapper, tmp_path / "vggt.pt", views=S, height=H, width=W, method=method)
    loaded = torch.jit.load(str(tmp_path / "vggt.pt"))
    assert loaded.g3ar_contract == 1 and loaded.g3ar_name == "vggt" and loaded.g3ar_resize == "vggt-crop"
    assert loaded.g3ar_target_size == 518 and loaded.g3ar_confidence == "exp-plus-one"
    assert loaded.g3ar_pixel_convention == "half_centers"
    assert loaded.g3ar_traced_views == (S if method == "trace" else 0)
    out = loaded(torch.rand(S, 3, H, W))
    assert torch.allclose(out["cam_from_world"].double(), cam_from_world, atol=1e-5)
    assert torch.allclose(out["intrinsics"][:, 0, 0].double(), fx, atol=1e-4)
    assert torch.allclose(out["depth"].double(), depth, atol=1e-5)


def test_exported_da3_file_normalises_its_input(tmp_path):
    _, cam_from_world, fx, fy, _ = truth(4)
    intrinsics = torch.zeros(S, 3, 3)
    intrinsics[:, 0, 0], intrinsics[:, 1, 1], intrinsics[:, 2, 2] = fx.float(), fy.float(), 1
    wrapper = g3ar.export.DA3Contract(DA3StandIn(cam_from_world.float(), intrinsics))
    loaded = g3ar.export.export(wrapper, tmp_path / "da3.pt", views=S, height=H, width=W, method="trace")
    out = loaded(torch.ones(S, 3, H, W))
    assert loaded.g3ar_resize == "upper-bound-resize" and loaded.g3ar_target_size == 504
    assert np.allclose(out["depth"].numpy(), 10 + (1 - 0.485) / 0.229, atol=1e-5)
    assert torch.allclose(out["cam_from_world"].double(), cam_from_world, atol=1e-6)


def test_missing_packages_are_named():
    from g3ar.backbones import require
    with pytest.raises(ImportError, match="needs the 'not-a-real-package' package"):
        require("not_a_real_module_xyz", "not-a-real-package")


def test_the_cpp_backbone_runs_an_exported_file(tmp_path):
    """The C++ TorchScriptBackbone (tests/torch, hidden case "[.exported]") loads a file this
    package exported and gets the stand-in's cameras back."""
    import os
    import pathlib
    import subprocess
    binary = pathlib.Path(os.environ.get("G3AR_CPP_BUILD", pathlib.Path(__file__).parents[2] / "build" / "cpp"))
    binary = binary / "tests" / "g3ar_test_torch"
    if not binary.exists():
        pytest.skip(f"{binary} not built (configure with G3AR_WITH_TORCH=ON)")
    q, cam_from_world, fx, fy, depth = truth(5)
    # The C++ side feeds vggt-crop inputs: 518 wide; images of 518 x 392 stay that size.
    h, w = 392, 518
    depth = 2 + torch.rand(S, h, w, dtype=torch.float64)
    pose_enc = torch.cat([cam_from_world[:, :, 3], q, (2 * torch.atan((h / 2) / fy))[:, None],
                          (2 * torch.atan((w / 2) / fx))[:, None]], dim=1).float()
    wrapper = g3ar.export.VGGTContract(VGGTStandIn(pose_enc, depth.float(), torch.ones(S, h, w) * 2))
    g3ar.export.export(wrapper, tmp_path / "vggt.pt", method="script")
    lines = [f"{S} {w} {h}"]
    for k in range(S):
        values = cam_from_world[k].flatten().tolist() + [fx[k].item(), fy[k].item(), depth[k, 3, 4].item()]
        lines.append(" ".join(f"{v:.12g}" for v in values))
    (tmp_path / "truth.txt").write_text("\n".join(lines) + "\n")
    env = dict(os.environ, G3AR_EXPORTED_MODEL=str(tmp_path / "vggt.pt"), G3AR_EXPORTED_TRUTH=str(tmp_path / "truth.txt"),
               G3AR_TEST_TMP=str(tmp_path / "cpp"))
    run = subprocess.run([str(binary), "[.exported]"], env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "1 test case" in run.stdout or "All tests passed" in run.stdout


def test_python_vggt_backbone_predicts_a_chunk_of_a_synthetic_survey(tmp_path):
    import g3ar.backbones
    import g3ar.synth
    g3ar.synth.make_scene("tiny", seed=3, out=tmp_path / "ds", point_spacing=5.0)
    images = g3ar.ImageCollection.from_dataset(tmp_path / "ds")
    chunk = g3ar.Chunk()
    chunk.chunk_id = 7
    chunk.core_images = chunk.members = [0, 1, 2]
    # 640 x 480 under vggt-crop: 518 x 392.
    h, w = 392, 518
    q, cam_from_world, fx, fy, _ = truth(6)
    pose_enc = torch.cat([cam_from_world[:3, :, 3], q[:3], (2 * torch.atan((h / 2) / fy[:3]))[:, None],
                          (2 * torch.atan((w / 2) / fx[:3]))[:, None]], dim=1).float()
    depth = 2 + torch.rand(3, h, w)
    backbone = g3ar.backbones.VGGT(model=VGGTStandIn(pose_enc, depth, 1 + torch.rand(3, h, w)))
    assert backbone.name() == "vggt"
    prediction = backbone.predict(images, chunk)
    g3ar.check_prediction_for_chunk(prediction, chunk)
    assert (prediction.width, prediction.height) == (w, h) and prediction.chunk_id == 7
    first = prediction.images[0]
    assert np.allclose(first.cam_from_chunk.matrix()[:3], cam_from_world[0].numpy(), atol=1e-5)
    assert np.allclose(first.depth, depth[0].numpy()) and first.valid.all()
    assert np.allclose(first.to_original.apply([w / 2, h / 2]), [320, 240], atol=1e-9)  # half-pixel centres
    # The same object runs in the C++ scheduler.
    result = g3ar.ChunkScheduler([backbone]).run(images, [chunk])
    assert result.failed == [] and result.predictions[0].num_registered == 3


def test_backbones_name_the_missing_package():
    import importlib.util
    import g3ar.backbones
    if importlib.util.find_spec("vggt") is None:
        with pytest.raises(ImportError, match="'vggt' package"):
            g3ar.backbones.VGGT()
    if importlib.util.find_spec("pi3") is None:
        with pytest.raises(ImportError, match="'pi3' package"):
            g3ar.backbones.Pi3()
    if importlib.util.find_spec("depth_anything_3") is None:
        with pytest.raises(ImportError, match="depth-anything-3"):
            g3ar.backbones.DA3()
