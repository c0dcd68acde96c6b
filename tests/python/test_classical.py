import os

import numpy as np
import pytest

import g3ar
import g3ar.synth

from conftest import rotation_error_deg

SHARED_DATA = os.path.join(os.path.dirname(__file__), "..", "..", "..", "shared", "data")


def test_classical_backbone_on_a_rendered_flight(tmp_path):
    survey = g3ar.synth.make_scene("tiny", seed=4, out=tmp_path / "ds", point_spacing=5.0,
                                   flights=[g3ar.FlightSpec(name="nadir", altitude=60.0, half_extent=[40.0, 30.0])])
    images = g3ar.ImageCollection.from_dataset(tmp_path / "ds")
    matcher = g3ar.SiftMatcher()
    store = g3ar.FeatureStore(tmp_path / "features", matcher)
    built = g3ar.build_proximity_graph(images, store, matcher, g3ar.GpsRetriever())
    g3ar.save_graph_build_result(built, tmp_path / "graph")
    graph = g3ar.load_graph_build_result(tmp_path / "graph")  # what a later stage reads
    assert graph.graph.num_edges == built.graph.num_edges and len(graph.attempts) == len(built.attempts)
    chunk = g3ar.Chunk()
    chunk.chunk_id = 2
    chunk.members = list(range(len(images)))
    chunk.core_images = chunk.members
    options = g3ar.ClassicalBackboneOptions()
    options.mapper.min_init_inliers = 80
    backbone = g3ar.ClassicalBackbone(store, matcher, graph, options)
    assert backbone.name() == "classical" and isinstance(backbone, g3ar.Backbone)
    prediction = backbone.predict(images, chunk)
    report = backbone.last_report
    assert report.registered == prediction.num_registered >= 0.95 * len(images)
    assert report.points > 1000 and report.mean_reprojection_error_px < 1.0
    truth = survey.ground_truth(images)
    estimate = g3ar.Reconstruction()
    registered = []
    for p in prediction.images:
        if p.registered:
            r = g3ar.RegisteredImage()
            r.image_id = p.image_id
            r.cam_from_world = p.cam_from_chunk
            registered.append(r)
    estimate.images = registered
    component = g3ar.ReconstructionComponent()
    component.num_images = len(registered)
    estimate.components = [component]
    evaluation = g3ar.evaluate_poses(estimate, truth)
    assert evaluation.rotation_error_max_deg < 0.5
    # Sparse samples index the stored features.
    image = next(p for p in prediction.images if p.registered)
    features = store.get(images, image.image_id)
    assert not image.is_dense and image.num_keypoints > 100
    ids, uv = image.keypoint_ids, image.keypoint_uv
    assert (np.linalg.norm(uv - features.keypoints[ids], axis=1) < 4.5).all()
    assert ((image.keypoint_confidence > 0) & (image.keypoint_confidence <= 1)).all() and (image.keypoint_depth > 0).all()


def test_classical_backbone_reports_a_chunk_it_cannot_reconstruct(tmp_path):
    g3ar.synth.make_scene("tiny", seed=4, out=tmp_path / "ds",
                          flights=[g3ar.FlightSpec(name="nadir", altitude=60.0, half_extent=[20.0, 15.0])])
    images = g3ar.ImageCollection.from_dataset(tmp_path / "ds")
    matcher = g3ar.SiftMatcher()
    store = g3ar.FeatureStore(tmp_path / "features", matcher)
    empty = g3ar.build_proximity_graph(images, store, matcher, None,
                                       g3ar.GraphBuilderOptions(temporal_window=0, propagation=False))
    options = g3ar.ClassicalBackboneOptions()
    options.verify_new_pairs = False
    options.bridge_pairs_per_image = 0
    backbone = g3ar.ClassicalBackbone(store, matcher, empty, options)
    chunk = g3ar.Chunk()
    chunk.chunk_id = 0
    chunk.members = [0, 1]
    chunk.core_images = [0, 1]
    with pytest.raises(RuntimeError, match="no initial pair"):
        backbone.predict(images, chunk)
    bad = g3ar.ClassicalBackboneOptions()
    bad.default_focal_factor = -1.0
    with pytest.raises(ValueError, match="default_focal_factor"):
        bad.check()


def test_priors_and_metadata():
    prior = g3ar.IntrinsicsPrior()
    prior.focal_35mm = 24.0
    camera, source = g3ar.camera_from_prior(prior, 4000, 3000)
    assert source == g3ar.FocalSource.equivalent_35mm and camera.fx == pytest.approx(24.0 / 36.0 * 4000)
    camera, source = g3ar.camera_from_prior(g3ar.IntrinsicsPrior(), 4000, 3000)
    assert source == g3ar.FocalSource.default and camera.fx == pytest.approx(g3ar.DEFAULT_FOCAL_FACTOR * 4000)
    photo = os.path.join(SHARED_DATA, "odm_seneca", "images", "IMG_0447.jpg")
    if not os.path.exists(photo):
        pytest.skip("shared data not available")
    metadata = g3ar.read_image_metadata(photo)
    assert metadata.focal_mm == pytest.approx(4.3) and metadata.gps.latitude == pytest.approx(41.0348, abs=1e-3)
    with pytest.raises(RuntimeError, match="nothing.jpg"):
        g3ar.read_image_metadata(os.path.join(SHARED_DATA, "nothing.jpg"))


def test_features_made_elsewhere_are_put_into_the_store_and_used(tmp_path):
    g3ar.synth.make_scene("tiny", seed=4, out=tmp_path / "ds", point_spacing=5.0,
                          flights=[g3ar.FlightSpec(name="nadir", altitude=60.0, half_extent=[20.0, 15.0])])
    images = g3ar.ImageCollection.from_dataset(tmp_path / "ds")
    matcher = g3ar.SiftMatcher()
    extracted = matcher.extract(images.image_path(0))
    # Another tool's keypoints: these here, shifted and with their descriptors' order reversed.
    made = g3ar.ImageFeatures()
    made.width, made.height = extracted.width, extracted.height
    made.keypoints = np.asarray(extracted.keypoints) + 0.25
    made.scales = np.asarray(extracted.scales)
    made.descriptors = np.asarray(extracted.descriptors)[::-1].copy()
    store = g3ar.FeatureStore(tmp_path / "features", matcher)
    store.put(images, 0, made)
    got = g3ar.FeatureStore(tmp_path / "features", matcher).get(images, 0)
    np.testing.assert_array_equal(np.asarray(got.keypoints), np.asarray(made.keypoints))
    np.testing.assert_array_equal(np.asarray(got.descriptors), np.asarray(made.descriptors))
    assert store.extractions == 0
    bad = g3ar.ImageFeatures()
    bad.width, bad.height = made.width, made.height
    bad.keypoints, bad.scales = np.asarray(made.keypoints), np.asarray(made.scales)
    bad.descriptors = 2.0 * np.asarray(made.descriptors)
    with pytest.raises(ValueError, match=r"descriptor 0 has norm (2|1\.99)"):
        store.put(images, 1, bad)
    assert not store.path_for(images.image(1).name).exists()
