import numpy as np
import pytest

import g3ar
import g3ar.synth


def small_options():
    return dict(image_width=160, image_height=120, scene={"size_x": 160, "size_y": 120, "margin": 80})


def test_make_scene_writes_a_dataset_that_reads_back(tmp_path):
    survey = g3ar.synth.make_scene("tiny", seed=3, out=tmp_path / "ds", depth_maps=True, point_spacing=3.0,
                                   **small_options())
    assert survey.num_images > 20
    collection = g3ar.ImageCollection.from_dataset(tmp_path / "ds")
    assert len(collection) == survey.num_images
    assert collection.num_sequences == 2
    assert (tmp_path / "ds" / "gt" / "cameras.txt").exists()
    points, colors, _ = g3ar.read_ply(tmp_path / "ds" / "gt" / "points.ply")
    assert points.shape[1] == 3 and len(points) == len(colors) > 500
    depth_file = tmp_path / "ds" / "gt" / "depth" / collection.image(0).name.replace(".jpg", ".npy")
    depth = np.load(depth_file)
    assert depth.shape == (120, 160) and depth.dtype == np.float32 and (depth > 0).mean() > 0.9


def test_rendered_depth_matches_ray_casting():
    survey = g3ar.synth.make_scene("tiny", seed=1, **small_options())
    view = survey.render(0)
    assert view.rgb.shape == (120, 160, 3)
    camera, pose = survey.camera, survey.images[0].cam_from_world
    world_from_cam = pose.inverse()
    for u, v in [(10, 10), (80, 60), (150, 100)]:
        ray = np.array([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, 1.0])
        hit = survey.scene.ray_cast(world_from_cam.translation, world_from_cam.rotation @ ray)
        assert hit is not None
        assert view.depth[v, u] == pytest.approx(hit[0] / np.linalg.norm(ray), rel=1e-5)


def test_presets_and_overrides():
    assert set(g3ar.synth.PRESETS) == {"tiny", "small", "city", "large", "xlarge"}
    options = g3ar.SurveyOptions.preset_options("small", 0)
    assert len(options.flights) == 3
    assert options.flights[2].pattern == g3ar.FlightPattern.oblique
    with pytest.raises(ValueError, match="unknown survey preset"):
        g3ar.synth.make_scene("huge")
    survey = g3ar.synth.make_scene("tiny", flights=[g3ar.FlightSpec(name="only", altitude=70.0)], **small_options())
    assert {image.name.split("/")[0] for image in survey.images} == {"only"}


def test_simulated_backbone_chunks_merge_back():
    survey = g3ar.synth.make_scene("tiny", seed=2, **small_options())
    collection = survey.collection()
    backbone = g3ar.synth.simulated_backbone(survey, "exact", model_width=96, model_height=72)
    assert backbone.name == "simulated-exact"
    chunks = [g3ar.Chunk(chunk_id=k, core_images=list(range(6 * k, 6 * k + 6)),
                         members=list(range(6 * k, min(6 * k + 9, 18)))) for k in range(3)]
    graph = g3ar.ProximityGraph.from_arrays(collection.num_images,
                                            np.array([[i, i + 1] for i in range(17)], dtype=np.uint32),
                                            np.full(17, 400.0))
    predictions = [backbone.predict(collection, chunk) for chunk in chunks]
    assert predictions[0].images[0].depth.shape == (72, 96)
    chunk_graph = g3ar.ChunkGraph(chunks, graph)
    result = g3ar.ChunkAssembler().assemble(chunks, chunk_graph, g3ar.build_alignment_forest(chunk_graph),
                                            predictions)
    evaluation = g3ar.evaluate_poses(result.reconstruction, survey.ground_truth(collection))
    assert evaluation.num_registered == 18
    assert evaluation.ate_rmse < 0.05
    assert set(backbone.chunk_frames()) == {0, 1, 2}


def test_the_library_reports_its_progress_to_python_callbacks_and_tqdm_bars(tmp_path):
    """The renderer's progress (a C++ reporter on worker threads) reaches a Python callback,
    throttled, first and last update included; g3ar.progress.bars draws it as a tqdm bar."""
    import io

    import g3ar.progress

    heard = []
    g3ar.progress.set_callback(lambda *update: heard.append(update))
    try:
        survey = g3ar.synth.make_scene("tiny", seed=3, out=tmp_path / "a", **small_options())
    finally:
        g3ar.progress.set_callback(None)
    render = [u for u in heard if u[0] == "render"]
    assert render[0][1] == 0 and not render[0][4]
    assert render[-1] == ("render", survey.num_images, survey.num_images, render[-1][3], True)
    assert [u[1] for u in render] == sorted(u[1] for u in render)
    assert len(render) < survey.num_images  # throttled, not one call per image
    before = len(heard)
    g3ar.synth.make_scene("tiny", seed=3, out=tmp_path / "b", **small_options())
    assert len(heard) == before  # the callback removed: nothing more arrives

    pytest.importorskip("tqdm")
    drawn = io.StringIO()
    with g3ar.progress.bars(file=drawn, ascii=True):
        g3ar.synth.make_scene("tiny", seed=3, out=tmp_path / "c", **small_options())
    assert "render: 100%" in drawn.getvalue() and f"{survey.num_images}/{survey.num_images}" in drawn.getvalue()
