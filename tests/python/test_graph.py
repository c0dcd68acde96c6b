import numpy as np

import g3ar
import g3ar.synth


def test_graph_of_a_small_synthetic_dataset(tmp_path):
    g3ar.synth.make_scene("tiny", seed=4, out=tmp_path / "ds", point_spacing=5.0,
                          flights=[g3ar.FlightSpec(name="nadir", altitude=60.0, half_extent=[40.0, 30.0])])
    images = g3ar.ImageCollection.from_dataset(tmp_path / "ds")
    matcher = g3ar.SiftMatcher(g3ar.SiftMatcherOptions(max_features=2048))
    store = g3ar.FeatureStore(tmp_path / "features", matcher)
    result = g3ar.build_proximity_graph(images, store, matcher, g3ar.GpsRetriever(),
                                        g3ar.GraphBuilderOptions(temporal_window=2))
    graph = result.graph
    assert graph.num_images == len(images)
    assert graph.num_edges >= len(images) - 1
    # tau is calibrated at 4,096 features and scales with a smaller budget (2,048: half).
    assert g3ar.SIFT_MIN_WEIGHT == 15.0 and g3ar.SIFT_CALIBRATION_FEATURES == 4096
    tau = matcher.calibrated_min_weight()
    assert tau == 7.5
    assert g3ar.SiftMatcher(g3ar.SiftMatcherOptions(max_features=8192)).calibrated_min_weight() == 15.0
    assert (graph.weights >= tau).all()  # only verified edges, w_ij >= tau
    # Every attempt is recorded; the kept ones are exactly the edges.
    kept = [a for a in result.attempts if a.weight >= tau]
    assert len(result.attempts) == result.stats.pairs_tried and len(kept) == graph.num_edges
    # An explicit tau overrides the matcher's.
    strict = g3ar.GraphBuilderOptions(temporal_window=2)
    strict.verification.min_weight = g3ar.PAPER_MIN_WEIGHT
    assert g3ar.VerificationOptions().min_weight is None
    strict_graph = g3ar.build_proximity_graph(images, store, matcher, g3ar.GpsRetriever(), strict).graph
    assert (strict_graph.weights >= 200).all() and strict_graph.num_edges <= graph.num_edges
    a, b = graph.pairs[0]
    matches = result.inlier_matches(int(a), int(b))
    assert matches.shape[1] == 2 and len(matches) == graph.edges[0].num_inliers
    features = store.get(images, int(a))
    assert features.keypoints.shape[1] == 2 and len(features) > 100
    assert store.extractions == len(images)  # each image extracted once
    plan = g3ar.Chunker(g3ar.ChunkerOptions(partition_budget=6, chunk_budget=8)).plan(graph)
    assert sorted(i for c in plan.chunks for i in c.core_images) == list(range(len(images)))
