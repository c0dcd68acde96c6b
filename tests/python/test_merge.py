import numpy as np
import pytest

import g3ar
from conftest import random_sim3, rotation_error_deg


def test_solver_recovers_sim3_with_30_percent_outliers(rng):
    n = 10000
    truth = random_sim3(rng, translation=20.0)
    source = rng.uniform(-5, 5, size=(n, 3))
    target = truth * source + rng.normal(scale=0.01, size=(n, 3))
    outliers = rng.random(n) < 0.3
    directions = rng.normal(size=(outliers.sum(), 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    target[outliers] += directions * rng.uniform(1, 10, size=(outliers.sum(), 1)) * truth.scale
    solver = g3ar.Sim3Solver(g3ar.Sim3SolverOptions(delta=0.1 * truth.scale))
    result = solver.solve(source, target)
    estimate = result.target_from_source
    assert rotation_error_deg(estimate.rotation, truth.rotation) < 0.05
    assert abs(estimate.scale / truth.scale - 1) < 1e-3
    assert result.stats.points_used == n
    assert result.stats.inlier_fraction == pytest.approx(1 - outliers.mean(), abs=0.01)


def test_solver_degenerate_input_raises(rng):
    line = np.outer(np.arange(10.0), [1.0, 2.0, -1.0])
    with pytest.raises(ValueError, match="collinear"):
        g3ar.Sim3Solver().solve(line, line)
    with pytest.raises(ValueError, match="at least 3"):
        g3ar.solve_sim3_closed_form(np.zeros((2, 3)), np.zeros((2, 3)))
    points = rng.normal(size=(10, 3))
    bad = points.copy()
    bad[4, 0] = np.nan
    with pytest.raises(ValueError, match="correspondence 4"):
        g3ar.Sim3Solver().solve(points, bad)
    with pytest.raises(ValueError, match="positive weight"):
        g3ar.Sim3Solver().solve(points, points, np.zeros(10))


def hand_built_chunks():
    chunks = [g3ar.Chunk(chunk_id=k, core_images=core, members=members) for k, (core, members) in enumerate([
        ([0, 1, 2], [0, 1, 2, 3, 4]),
        ([3, 4, 5], [3, 4, 5, 2, 6]),
        ([6, 7, 8], [6, 7, 8, 5, 9]),
        ([9, 10, 11], [9, 10, 11, 2, 8]),
    ])]
    pairs = np.array([[0, 1], [2, 3], [1, 4], [2, 9], [5, 6], [8, 9], [7, 10], [0, 7]], dtype=np.uint32)
    weights = np.array([1000, 300, 500, 2000, 400, 350, 600, 900], dtype=float)
    return chunks, g3ar.ProximityGraph.from_arrays(12, pairs, weights)


def test_chunk_graph_eta_and_mst_on_a_hand_built_layout():
    chunks, proximity = hand_built_chunks()
    graph = g3ar.ChunkGraph(chunks, proximity)
    eta = {(e.chunk_index1, e.chunk_index2): e.eta for e in graph.edges}
    assert eta == {(0, 1): 1500.0, (0, 3): 2000.0, (1, 2): 800.0, (1, 3): 0.0, (2, 3): 1200.0}
    forest = g3ar.build_alignment_forest(graph, "mst")
    tree = {(graph.edges[e].chunk_index1, graph.edges[e].chunk_index2) for e in forest.tree_edges()}
    assert tree == {(0, 3), (0, 1), (2, 3)}
    assert forest.roots == [0]
    assert forest.parent == [-1, 0, 3, 0]
    chain = g3ar.build_alignment_forest(graph, g3ar.AlignmentTopology.temporal_chain)
    assert {(graph.edges[e].chunk_index1, graph.edges[e].chunk_index2) for e in chain.tree_edges()} == \
        {(0, 1), (1, 2), (2, 3)}


def test_assembler_recovers_chunk_frames_of_a_synthetic_survey():
    scene = g3ar.make_synthetic_chunks(g3ar.SyntheticChunksOptions(seed=5))
    graph = g3ar.ChunkGraph(scene.chunks, scene.graph)
    forest = g3ar.build_alignment_forest(graph)
    result = g3ar.ChunkAssembler().assemble(scene.chunks, graph, forest, scene.predictions)
    assert result.num_failed_alignments == 0
    root = forest.roots[0]
    for k, world_from_chunk in enumerate(result.world_from_chunk):
        expected = scene.chunk_from_world[root] * scene.chunk_from_world[k].inverse()
        np.testing.assert_allclose(world_from_chunk.matrix(), expected.matrix(), atol=1e-8)
    evaluation = g3ar.evaluate_poses(result.reconstruction, scene.ground_truth)
    assert evaluation.coverage == 1.0
    assert evaluation.ate_rmse < 1e-8
    assert result.reconstruction.points.shape == (result.reconstruction.num_points, 3)


def test_assembler_reports_missing_chunks_and_loses_nothing():
    scene = g3ar.make_synthetic_chunks(g3ar.SyntheticChunksOptions(seed=6))
    graph = g3ar.ChunkGraph(scene.chunks, scene.graph)
    forest = g3ar.build_alignment_forest(graph)
    dropped = scene.chunks[forest.roots[0]].chunk_id
    predictions = [p for p in scene.predictions if p.chunk_id != dropped]
    result = g3ar.ChunkAssembler().assemble(scene.chunks, graph, forest, predictions)
    assert result.missing_chunks == [dropped]
    assert result.num_failed_alignments >= 1
    assert all(a.status == g3ar.AlignmentStatus.missing_prediction for a in result.alignments if not a.ok)
    placed = {image.image_id for image in result.reconstruction.images}
    assert len(placed) + len(result.unplaced_images) == len(scene.ground_truth)


def test_assembler_sets_aside_a_prediction_with_nan():
    scene = g3ar.make_synthetic_chunks(g3ar.SyntheticChunksOptions(seed=7))
    graph = g3ar.ChunkGraph(scene.chunks, scene.graph)
    predictions = list(scene.predictions)
    predictions[2].images[0].cam_from_chunk = g3ar.Rigid3d(np.eye(3), [np.nan, 0.0, 0.0])
    result = g3ar.ChunkAssembler().assemble(scene.chunks, graph, g3ar.build_alignment_forest(graph),
                                            predictions)
    assert [chunk for chunk, _ in result.rejected_predictions] == [predictions[2].chunk_id]
    assert "finite rigid pose" in result.rejected_predictions[0][1]
    assert np.isfinite(result.reconstruction.projection_centers()).all()


def test_chunker_plans_a_synthetic_survey_graph(tmp_path):
    scene = g3ar.make_synthetic_chunks(g3ar.SyntheticChunksOptions(seed=11, dense=False))
    plan = g3ar.Chunker(g3ar.ChunkerOptions(partition_budget=20, chunk_budget=26)).plan(scene.graph)
    cores = sorted(i for chunk in plan.chunks for i in chunk.core_images)
    assert cores == list(range(len(scene.ground_truth)))
    assert all(len(c.core_images) <= 20 and len(c.members) <= 26 for c in plan.chunks)
    plan.save(tmp_path / "plan.bin")
    loaded = g3ar.ChunkPlan.load(tmp_path / "plan.bin")
    assert [c.members for c in loaded.chunks] == [c.members for c in plan.chunks]
    sequential = g3ar.sequential_chunks(100, g3ar.SequentialChunkerOptions(chunk_size=40, overlap=10))
    # step 30: members [0, 40), [30, 70), [60, 100); the last core runs to the end
    assert [len(c.members) for c in sequential.chunks] == [40, 40, 40]
    assert sequential.chunks[2].core_images == list(range(60, 100))
