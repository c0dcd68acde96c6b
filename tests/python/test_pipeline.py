"""The pipeline end to end on the tiny synthetic survey, through its three front doors: the native
`g3ar` command, `python -m g3ar` (with a Python backbone) and g3ar.Pipeline; exports read back by
pycolmap and g3ar, the HTML report, resuming a partial inference, and one-line errors."""
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import g3ar

ROOT = Path(__file__).resolve().parents[2]
NATIVE = ROOT / "build" / "cpp" / "bin" / "g3ar"


def native():
    if not NATIVE.exists():
        pytest.skip(f"{NATIVE} is not built (scripts/build.sh)")
    return str(NATIVE)


HERE = Path(__file__).parent


def run(command, **kwargs):
    env = dict(os.environ, G3AR_REPORT_PYTHON=sys.executable, PYTHONPATH=kwargs.pop("pythonpath", ""))
    return subprocess.run([str(part) for part in command], capture_output=True, text=True, env=env, **kwargs)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    dataset = tmp_path_factory.mktemp("tiny")
    g3ar.synth.make_scene("tiny", seed=1, out=dataset)
    return dataset


@pytest.fixture(scope="module")
def classical_run(tiny, tmp_path_factory):
    """`g3ar run` with the classical backbone (the README's main job, on tiny), with the fast
    preset: the paper preset's 4,096-feature graph took most of this module's 11 minutes in CI
    (the evaluation harness's quick mode runs brighton_beach with the paper preset)."""
    workspace = tmp_path_factory.mktemp("ws") / "classical"
    result = run([native(), "run", tiny, "--workspace", workspace, "--backbone", "classical", "--preset", "fast"])
    assert result.returncode == 0, result.stderr
    return workspace, result


def test_run_registers_every_image_and_reports(classical_run):
    workspace, result = classical_run
    assert "registered 67 of 67 images (100.0%) in 1 component(s)" in result.stdout
    for stage in ["images", "graph", "chunk", "infer", "merge"]:
        assert any(line.startswith(stage) and " ran " in line for line in result.stdout.splitlines()), stage
    metrics = json.loads((workspace / "eval" / "metrics.json").read_text())
    assert metrics["coverage"] == 1.0
    assert metrics["ate"]["rmse"] < 0.5         # metres; the scene spans ~240 m
    assert metrics["ate_relative"] < 0.002
    summary = json.loads((workspace / "summary.json").read_text())
    assert summary["registered"] == 67 and summary["components"] == 1
    assert [s["stage"] for s in summary["stages"]] == ["images", "graph", "chunk", "infer", "merge"]
    # A rerun reuses every stage.
    again = run([native(), "run", summary["dataset"], "--workspace", workspace])
    assert again.returncode == 0, again.stderr
    assert sum(" reused " in line for line in again.stdout.splitlines()) == 5


def test_exports_load_back(classical_run, tmp_path):
    pycolmap = pytest.importorskip("pycolmap")
    workspace, _ = classical_run
    model = g3ar.Pipeline.open(workspace).merge().reconstruction
    images = {image.image_id: image for image in model.images}
    names = {}
    for row, line in enumerate((workspace / "images" / "manifest.csv").read_text().splitlines()[1:]):
        names[line.split(",")[0]] = row
    for fmt in ["colmap-text", "colmap-binary"]:
        out = tmp_path / fmt
        result = run([native(), "export", workspace, "--format", fmt, "--out", out])
        assert result.returncode == 0, result.stderr
        theirs = pycolmap.Reconstruction(str(out))
        assert len(theirs.images) == len(images) == 67
        # The refinement shares one camera per physical camera, SIMPLE_RADIAL as refined.
        assert len(theirs.cameras) == 1 and theirs.cameras[1].model_name == "SIMPLE_RADIAL"
        for image in theirs.images.values():
            ours = images[names[image.name]]
            camera = theirs.cameras[image.camera_id]
            np.testing.assert_allclose([camera.focal_length_x, camera.focal_length_y, camera.principal_point_x,
                                        camera.principal_point_y, camera.params[3]],
                                       [ours.camera.fx, ours.camera.fy, ours.camera.cx + 0.5, ours.camera.cy + 0.5,
                                        ours.camera.k1], rtol=1e-12)
            pose = image.cam_from_world() if callable(image.cam_from_world) else image.cam_from_world
            np.testing.assert_allclose(np.asarray(pose.matrix()), ours.cam_from_world.matrix3x4(), atol=1e-9)
        # Every sparse point with its track; COLMAP's own reprojection errors are g3ar's.
        sparse = model.sparse_points
        assert len(theirs.points3D) == len(sparse) > 5000  # 9,316 on this workspace
        assert theirs.compute_num_observations() == sum(len(p.track) for p in sparse)
        theirs.update_point_3d_errors()  # recomputed by COLMAP from its cameras, poses and 2-D points
        their_errors = np.array([theirs.points3D[k + 1].error for k in range(len(sparse))])
        np.testing.assert_allclose(their_errors, [p.error_px for p in sparse], atol=1e-5)  # text: 9 digits
        # COLMAP's mean is over points.
        assert theirs.compute_mean_reprojection_error() == pytest.approx(np.mean(their_errors), rel=1e-9)
        assert np.mean(their_errors) < 1.0
    ply = tmp_path / "cloud.ply"
    result = run([native(), "export", workspace, "--format", "ply", "--out", ply, "--voxel", "2.0"])
    assert result.returncode == 0, result.stderr
    points, colors, confidence = g3ar.read_ply(ply)
    full, _, _ = g3ar.export_point_cloud(model)
    assert 0 < len(points) < len(full) == model.num_points
    assert colors.shape == points.shape and len(confidence) == len(points)
    transforms = json.loads((workspace / "exports" / "transforms.json").read_text())
    assert len(transforms["frames"]) == 67
    sparse_ply, _, _ = g3ar.read_ply(workspace / "exports" / transforms["ply_file_path"])
    assert len(sparse_ply) == len(model.sparse_points)


def test_report_has_its_figures(classical_run):
    workspace, _ = classical_run
    result = run([native(), "report", workspace])
    assert result.returncode == 0, result.stderr
    page = (workspace / "report" / "index.html").read_text()
    for figure in ["positions", "graph", "partition", "tree", "timings"]:
        assert (workspace / "report" / f"{figure}.png").stat().st_size > 1000
    assert page.count("<img") >= 5
    assert "coverage" in page and "ATE RMSE" in page
    # Other libraries' debug messages stay out (matplotlib's font matching printed ~400 lines).
    assert "findfont" not in result.stderr and len(result.stderr.splitlines()) < 10, result.stderr
    quiet = run([native(), "report", workspace, "-q", "--out", workspace / "report" / "quiet.html"])
    assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr
    verbose = run([native(), "report", workspace, "-v", "--out", workspace / "report" / "verbose.html"])
    assert verbose.returncode == 0 and "findfont" not in verbose.stderr, verbose.stderr
    info = run([native(), "info", workspace, "-q"])
    assert info.returncode == 0 and "merge" in info.stdout, info.stderr


def test_python_pipeline_exposes_every_stage(classical_run, tiny, tmp_path):
    workspace, _ = classical_run
    pipeline = g3ar.Pipeline.open(workspace)
    assert pipeline.images().num_images == 67
    graph = pipeline.graph()
    assert graph.graph.num_edges > 100
    plan = pipeline.plan()
    assert pipeline.predicted_chunks() == [chunk.chunk_id for chunk in plan.chunks]
    prediction = pipeline.prediction(0)
    assert prediction.num_registered > 60 and prediction.images[0].num_keypoints > 100  # sparse: classical
    merge = pipeline.merge()
    points = merge.reconstruction.points
    assert isinstance(points, np.ndarray) and points.shape[1] == 3 and points.shape[0] > 1000
    assert all(run.reused for run in pipeline.stage_runs)
    assert merge.georeference[0].num_images == 67   # GPS in the manifest: local ENU, metres
    written = json.loads((workspace / "eval" / "metrics.json").read_text())
    evaluation = pipeline.evaluate(tiny / "gt")  # by default into the workspace, as `g3ar eval`
    assert evaluation.poses.coverage == 1.0 and evaluation.poses.ate_rmse == pytest.approx(written["ate"]["rmse"])
    pipeline.evaluate(tiny / "gt", metrics_path=tmp_path / "elsewhere.json")
    assert json.loads((tmp_path / "elsewhere.json").read_text())["ate"] == written["ate"]


def test_python_m_g3ar_with_a_python_backbone_and_partial_inference(classical_run, tiny, tmp_path):
    workspace = tmp_path / "ws"
    shutil.copytree(classical_run[0], workspace)  # features and graph are reused
    options = tmp_path / "options.json"
    options.write_text(json.dumps({"chunking": {"partition_budget": 20, "chunk_budget": 28},
                                   "backbone": {"spec": "python:tiny_backbone.TinySimulated"}}))
    python_m = [sys.executable, "-m", "g3ar"]
    # Prepare the plan, predict chunks 0-1 only, then the rest with `run`.
    result = run(python_m + ["run", tiny, "--workspace", workspace, "--options", options, "--preset", "fast",
                             "--no-export", "--from", "chunk"], pythonpath=str(HERE), timeout=600)
    assert result.returncode == 0, result.stderr
    assert "(0 missing, 0 rescue)" in result.stdout
    chunks = sorted(workspace.glob("predictions/chunk_*.g3p"))
    assert len(chunks) >= 3
    first = {path.name: path.stat().st_mtime_ns for path in chunks[:2]}
    for path in chunks[2:]:
        path.unlink()
    partial = run(python_m + ["infer", workspace, "--chunks", "0-1"], pythonpath=str(HERE))
    assert partial.returncode == 0, partial.stderr
    assert "0 of 2 requested chunks predicted now, 2 already present" in partial.stdout
    merged = run(python_m + ["merge", workspace], pythonpath=str(HERE))
    assert merged.returncode == 0, merged.stderr
    assert f"({len(chunks) - 2} missing, 0 rescue)" in merged.stdout
    rest = run(python_m + ["infer", workspace], pythonpath=str(HERE))
    assert rest.returncode == 0, rest.stderr
    assert f"{len(chunks) - 2} of {len(chunks)} requested chunks predicted now, 2 already present" in rest.stdout
    assert {p: (workspace / "predictions" / p).stat().st_mtime_ns for p in first} == first  # not redone
    assert "with python-simulated" in rest.stderr  # the log line of the inference
    sidecar = json.loads((workspace / "predictions" / chunks[0].with_suffix(".json").name).read_text())
    assert sidecar["backbone"] == "simulated-pi3" and sidecar["host"]  # as the prediction names itself
    final = run(python_m + ["merge", workspace], pythonpath=str(HERE))
    assert "registered 67 of 67" in final.stdout and "(0 missing, 0 rescue)" in final.stdout
    # --redo with a chunk list: every id is checked before anything is deleted, and only the
    # chunks named are predicted again.
    predictions = lambda: {p.name: p.stat().st_mtime_ns for p in workspace.glob("predictions/chunk_*.g3p")}
    before = predictions()
    bad = run(python_m + ["infer", workspace, "--chunks", "1,9999", "--redo"], pythonpath=str(HERE))
    assert bad.returncode == 1 and "chunk 9999 does not exist" in bad.stderr, bad.stderr
    assert predictions() == before
    redo = run(python_m + ["infer", workspace, "--chunks", "1", "--redo"], pythonpath=str(HERE))
    assert redo.returncode == 0, redo.stderr
    assert "1 of 1 requested chunks predicted now, 0 already present" in redo.stdout
    after = predictions()
    assert after.keys() == before.keys() and after["chunk_00001.g3p"] != before["chunk_00001.g3p"]
    assert {k: v for k, v in after.items() if k != "chunk_00001.g3p"} == \
        {k: v for k, v in before.items() if k != "chunk_00001.g3p"}


def test_errors_are_one_line_with_a_nonzero_code(classical_run, tiny, tmp_path):
    workspace, _ = classical_run
    cases = [
        ([native(), "export", workspace, "--format", "obj", "--out", tmp_path / "x"], 1, "unknown export format 'obj'"),
        ([native(), "run", tmp_path / "missing", "--workspace", tmp_path / "w"], 2, "missing"),
        ([native(), "merge", tmp_path], 1, "not a g3ar workspace"),
        ([native(), "infer", workspace, "--chunks", "7"], 1, "chunk 7 does not exist"),
        ([native(), "run", tiny, "--workspace", tmp_path / "w2", "--backbone", "python:x.Y"], 1,
         "python -m g3ar"),
        ([native(), "frobnicate"], 2, "frobnicate"),
        # Checked before any work, and not kept in workspace.json (later commands would use it).
        ([native(), "run", tiny, "--workspace", workspace, "--backbone", "foobar"], 1, "unknown backbone 'foobar'"),
        ([native(), "run", tiny, "--workspace", workspace, "--backbone", f"torchscript:{tmp_path / 'none.pt'}"], 1,
         "none.pt"),
        ([native(), "run", tiny, "--workspace", workspace, "--gt", tmp_path / "nowhere"], 1, "no ground truth there"),
        ([native(), "run", tiny, "--workspace", workspace, "--workers", "0"], 2, "not in range 1 to 1048576"),
    ]
    settings = (workspace / "workspace.json").read_bytes()
    for command, code, text in cases:
        result = run(command)
        assert result.returncode == code, (command, result.stderr)
        lines = result.stderr.strip().splitlines()  # progress messages may come first
        errors = [line for line in lines if "error:" in line]
        assert errors == [lines[-1]] and text in lines[-1], (command, result.stderr)
        assert "proximity graph" not in result.stderr, (command, result.stderr)
    assert (workspace / "workspace.json").read_bytes() == settings


def test_pipeline_options_are_dataclasses_with_presets():
    options = g3ar.PipelineOptions.preset_options("wide-retrieval")
    assert options.graph.retrieval.k == 300
    options.mergefrom({"backbone": {"spec": "simulated:vggt"}, "chunking": {"partition_budget": 40}})
    back = g3ar.PipelineOptions.from_json(options.to_json())
    assert back.todict() == options.todict()
    with pytest.raises(ValueError, match="kk"):
        g3ar.PipelineOptions.from_json('{"graph": {"retrieval": {"kk": 1}}}')
    assert g3ar.parse_chunk_list("3,7-9") == [3, 7, 8, 9]
    assert {"classical", "simulated"} <= set(g3ar.registered_backbones())


def test_native_run_with_a_torchscript_backbone(classical_run, tiny, tmp_path):
    """--backbone torchscript:FILE on a file g3ar.export wrote (a stand-in with VGGT's outputs)."""
    torch = pytest.importorskip("torch")
    import g3ar.export

    if "torchscript" not in run([native(), "info"]).stdout:
        pytest.skip("this g3ar was built without libtorch")

    class PlaneStandIn(torch.nn.Module):
        """VGGT's raw outputs for views on a line looking at a plane 2 units away."""

        def forward(self, images: torch.Tensor):
            s, _, h, w = images.shape
            pose = torch.zeros(1, s, 9)
            pose[0, :, 0] = torch.arange(s, dtype=torch.float32) * 0.05
            pose[0, :, 6] = 1.0  # identity quaternion (xyzw)
            pose[0, :, 7] = 1.0  # field of view, height (radians)
            pose[0, :, 8] = 1.2  # field of view, width
            return {"pose_enc": pose, "depth": 2 * torch.ones(1, s, h, w, 1), "depth_conf": 2 * torch.ones(1, s, h, w)}

    model = tmp_path / "plane.pt"
    g3ar.export.export(g3ar.export.VGGTContract(PlaneStandIn()), model, method="script")
    workspace = tmp_path / "ws"
    shutil.copytree(classical_run[0], workspace)
    result = run([native(), "run", tiny, "--workspace", workspace, "--backbone", f"torchscript:{model}",
                  "--no-export"])
    assert result.returncode == 0, result.stderr
    assert any(line.startswith("infer") and " ran " in line for line in result.stdout.splitlines())
    sidecar = json.loads(next(workspace.glob("predictions/chunk_*.json")).read_text())
    assert sidecar["backbone"] == "vggt"
    prediction = g3ar.Pipeline.open(workspace).prediction(0)
    assert prediction.width == 518 and prediction.images[0].is_dense
    np.testing.assert_allclose(prediction.images[0].depth, 2.0)


def stage_status(stdout):
    """The summary table's status per stage ('ran' or 'reused')."""
    rows = [line.split() for line in stdout.splitlines()]
    return {row[0]: row[1] for row in rows if len(row) >= 2 and row[0] in ("images", "graph", "chunk", "infer",
                                                                          "merge")}


def test_a_second_writer_is_refused_with_the_holders_pid_and_changes_nothing(classical_run, tmp_path):
    import fcntl

    workspace = tmp_path / "ws"
    shutil.copytree(classical_run[0], workspace)
    dataset = json.loads((workspace / "summary.json").read_text())["dataset"]
    settings = (workspace / "workspace.json").read_bytes()
    sidecars = sorted(p.name for p in workspace.glob("predictions/chunk_*.json"))
    with open(workspace / ".g3ar.lock", "a+") as holder:  # another process writing the workspace
        fcntl.flock(holder, fcntl.LOCK_EX | fcntl.LOCK_NB)
        holder.truncate(0)
        holder.write("pid 4242 on survey-node, since 2026-12-24T00:00:00Z")
        holder.flush()
        for command in ([native(), "run", dataset, "--workspace", workspace, "--backbone", "simulated"],
                        [native(), "infer", workspace, "--redo"],
                        [native(), "export", workspace, "--format", "ply", "--out", tmp_path / "points.ply"]):
            result = run(command)
            assert result.returncode == 1, (command, result.stdout, result.stderr)
            assert "is in use by another g3ar process (pid 4242 on survey-node" in result.stderr, result.stderr
        assert (workspace / "workspace.json").read_bytes() == settings  # the refused backbone is not kept
        assert sorted(p.name for p in workspace.glob("predictions/chunk_*.json")) == sidecars  # nothing forgotten
        assert not (tmp_path / "points.ply").exists()
        info = run([native(), "info", workspace])  # a reader needs no lock
        assert info.returncode == 0 and "backbone classical" in info.stdout, info.stderr
        fcntl.flock(holder, fcntl.LOCK_UN)
    again = run([native(), "run", dataset, "--workspace", workspace])
    assert again.returncode == 0, again.stderr
    assert set(stage_status(again.stdout).values()) == {"reused"}


def test_torn_records_are_reported_once_and_computed_again(classical_run, tmp_path):
    workspace = tmp_path / "ws"
    shutil.copytree(classical_run[0], workspace)
    dataset = json.loads((workspace / "summary.json").read_text())["dataset"]
    (workspace / "predictions" / "stage.json").write_bytes(b"")  # what a full disk left under an older g3ar
    sidecar = sorted(workspace.glob("predictions/chunk_*.json"))[0]
    sidecar.write_bytes(sidecar.read_bytes()[:20])  # a copy cut short
    result = run([native(), "run", dataset, "--workspace", workspace])
    assert result.returncode == 0, result.stderr
    assert result.stderr.count("stage.json is damaged") == 1, result.stderr
    assert result.stderr.count(f"{sidecar.name} is damaged") == 1, result.stderr
    status = stage_status(result.stdout)
    assert status["graph"] == "reused" and status["infer"] == "ran" and status["merge"] == "ran"
    assert "registered 67 of 67" in result.stdout
    assert json.loads(sidecar.read_text())["backbone"] == "classical"  # written anew
    again = run([native(), "run", dataset, "--workspace", workspace])
    assert set(stage_status(again.stdout).values()) == {"reused"} and "damaged" not in again.stderr


def test_a_full_disk_says_so_and_the_rerun_resumes_once_space_is_freed(classical_run, tiny, tmp_path):
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a small tmpfs needs root")
    disk = tmp_path / "disk"
    disk.mkdir()
    # Room for the features and the graph of this preset, not for the simulated predictions.
    needed = sum(p.stat().st_size for folder in ("features", "graph", "chunks", "images")
                 for p in (classical_run[0] / folder).rglob("*") if p.is_file())
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={needed + (1 << 20)}", "tmpfs", str(disk)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.strip()}")
    try:
        workspace = disk / "ws"
        command = [native(), "run", tiny, "--workspace", workspace, "--backbone", "simulated", "--preset", "fast"]
        full = run(command)
        assert full.returncode == 1, full.stdout
        assert "disk full: cannot write " + str(workspace) in full.stderr, full.stderr
        files = [p for p in workspace.rglob("*") if p.is_file()]
        assert not [p for p in files if ".g3ar-tmp-" in p.name]      # no temporary file left
        assert not [p for p in files if p.stat().st_size == 0]       # no empty file under a real name
        subprocess.run(["mount", "-o", "remount,size=2g", str(disk)], check=True)
        resumed = run(command)
        assert resumed.returncode == 0, resumed.stderr
        assert "registered 67 of 67" in resumed.stdout
        assert stage_status(resumed.stdout)["graph"] == "reused"
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)


def test_one_photo_is_refused_before_any_work_and_a_relative_new_workspace_runs(tiny, tmp_path):
    """A folder of one photo says so at once (it said the inference failed, after the graph
    stage); two photos, run from their parent with a workspace named relatively that does not exist
    yet, register (the command line's lock by the relative name and the pipeline's by the absolute
    one are one lock: the second refused the process its own workspace)."""
    names = sorted(p.relative_to(tiny / "images") for p in (tiny / "images" / "nadir").glob("*.jpg"))[:2]
    rows = (tiny / "metadata.csv").read_text().splitlines()
    for count in (1, 2):
        dataset = tmp_path / f"photos_{count}"
        (dataset / "images" / "nadir").mkdir(parents=True)
        for name in names[:count]:
            shutil.copy(tiny / "images" / name, dataset / "images" / name)
        listed = [row for row in rows[1:] if row.split(",")[0] in {str(n) for n in names[:count]}]
        (dataset / "metadata.csv").write_text("\n".join([rows[0]] + listed) + "\n")
    one = run([native(), "run", "photos_1", "--workspace", "ws_1"], cwd=tmp_path)
    assert one.returncode == 1, one.stdout
    assert "holds 1 image: registration needs at least 2 photos" in one.stderr, one.stderr
    assert not (tmp_path / "ws_1" / "features").exists()  # no work was done
    two = run([native(), "run", "photos_2", "--workspace", "new/ws_2", "--preset", "fast"], cwd=tmp_path)
    assert two.returncode == 0, two.stderr
    assert "registered 2 of 2" in two.stdout, two.stdout


def test_a_read_only_workspace_is_read_exported_and_evaluated_without_a_write(classical_run, tiny, tmp_path):
    """A workspace on a read-only mount (an archive, a colleague's share): the reading commands
    work and leave it as it was; a command that must write it says why it cannot."""
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("a read-only bind mount needs root (root also ignores chmod)")
    source, workspace = tmp_path / "source", tmp_path / "ro"
    shutil.copytree(classical_run[0], source)
    workspace.mkdir()
    subprocess.run(["mount", "--bind", str(source), str(workspace)], check=True)
    try:
        subprocess.run(["mount", "-o", "remount,bind,ro", str(workspace)], check=True)
        before = {p: (p.stat().st_mtime_ns, p.stat().st_size) for p in source.rglob("*")}
        info = run([native(), "info", workspace])
        assert info.returncode == 0 and "merge    done" in info.stdout, info.stderr
        exported = run([native(), "export", workspace, "--format", "colmap-text", "--out", tmp_path / "colmap"])
        assert exported.returncode == 0, exported.stderr
        assert (tmp_path / "colmap" / "images.txt").read_bytes() == \
            (source / "exports" / "colmap" / "images.txt").read_bytes()
        evaluated = run([native(), "eval", workspace, "--gt", tiny / "gt"])
        assert evaluated.returncode == 0, evaluated.stderr
        assert "ATE" in evaluated.stdout and "is read-only: the metrics are not written" in evaluated.stderr
        elsewhere = run([native(), "eval", workspace, "--gt", tiny / "gt", "--out", tmp_path / "metrics.json"])
        assert elsewhere.returncode == 0, elsewhere.stderr
        assert json.loads((tmp_path / "metrics.json").read_text())["coverage"] == 1.0
        written = run([native(), "run", tiny, "--workspace", workspace, "--preset", "paper"])
        assert written.returncode == 1 and "Read-only file system" in written.stderr, written.stderr
        assert {p: (p.stat().st_mtime_ns, p.stat().st_size) for p in source.rglob("*")} == before
    finally:
        subprocess.run(["umount", "-l", str(workspace)], capture_output=True)


def test_a_name_the_colmap_export_cannot_hold_is_refused_before_any_work(tiny, tmp_path):
    dataset = tmp_path / "spaced"
    shutil.copytree(tiny, dataset)
    (dataset / "images" / "nadir" / "00003.jpg").rename(dataset / "images" / "nadir" / "frame 3.jpg")
    manifest = dataset / "metadata.csv"
    manifest.write_text(manifest.read_text().replace("nadir/00003.jpg", "nadir/frame 3.jpg"))
    shutil.copy(dataset / "images" / "nadir" / "00004.jpg", dataset / "images" / "nadir" / "unlisted.jpg")
    result = run([native(), "run", dataset, "--workspace", tmp_path / "ws"])
    assert result.returncode == 1, result.stdout
    # A photo the manifest does not list is left out, and said so.
    assert "left out, not in metadata.csv: 1 image file(s) under" in result.stderr, result.stderr
    assert "nadir/unlisted.jpg" in result.stderr
    assert "image 'nadir/frame 3.jpg': COLMAP's text model cannot hold" in result.stderr, result.stderr
    assert "proximity graph" not in result.stderr  # refused before the graph, not after every stage


def _thread_cpu_ticks(pid):
    """CPU clock ticks (user + system) of each live thread of `pid`."""
    ticks = {}
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue  # the thread ended between the listing and the read
        ticks[int(task.name)] = int(fields[11]) + int(fields[12])  # utime, stime (fields 14, 15)
    return ticks


def test_threads_1_keeps_one_thread_busy(tiny, tmp_path):
    """`--threads 1` bounds every pool (g3ar's, OpenCV's inside SIFT and the graph's
    verification, the refinement's Ceres): sampled every 0.25 s through the whole run, no second
    thread is busy, and the process's CPU time stays within its wall time. (Before, OpenCV's
    pool ran beside g3ar's thread: 2-5 busy threads.)"""
    if not Path("/proc/self/task").is_dir():
        pytest.skip("needs /proc")
    command = [native(), "run", tiny, "--workspace", tmp_path / "ws", "--backbone", "simulated", "--preset", "fast",
               "--threads", "1", "--no-export", "-q"]
    log = tmp_path / "run.log"
    start = time.perf_counter()
    with open(log, "wb") as sink:
        process = subprocess.Popen([str(part) for part in command], stdout=sink, stderr=subprocess.STDOUT)
    tick = os.sysconf("SC_CLK_TCK")
    window = 0.25
    previous, second_busiest, worked = _thread_cpu_ticks(process.pid), [], {}
    while True:
        pid, status, usage = os.wait4(process.pid, os.WNOHANG)  # the child's own rusage once it ended
        if pid == process.pid:
            break
        time.sleep(window)
        now = _thread_cpu_ticks(process.pid)
        deltas = sorted((now[t] - previous.get(t, 0) for t in now), reverse=True)
        if now:
            second_busiest.append(deltas[1] / tick / window if len(deltas) > 1 else 0.0)
            previous = now
            worked.update({t: max(worked.get(t, 0), ticks) for t, ticks in now.items()})
    wall = time.perf_counter() - start
    process.returncode = os.waitstatus_to_exitcode(status)
    assert process.returncode == 0, log.read_text()
    assert len(second_busiest) >= 8, "the run was too short to sample"
    # Threads that did any work: one (OpenCV's pool, when it ran, added a thread per core, and
    # each did some of the work however loaded the machine was).
    busy_threads = [t for t, ticks in worked.items() if ticks / tick >= 0.1]
    assert len(busy_threads) == 1, {t: worked[t] / tick for t in worked}
    # A second thread at more than 30% of a core in any window is a second pool at work.
    assert max(second_busiest) < 0.3, sorted(second_busiest)[-5:]
    assert usage.ru_utime + usage.ru_stime < 1.05 * wall + 0.3, (usage.ru_utime, usage.ru_stime, wall)
