import json

import numpy as np
import pytest

import g3ar
from conftest import random_sim3

OCTAHEDRON = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)


def test_ate_matches_hand_computation(rng):
    # Saddle perturbation: no translation, rotation or scale component (see the C++ test).
    perturbed = OCTAHEDRON.copy()
    perturbed[[0, 1], 2] += 0.1
    perturbed[[2, 3], 2] -= 0.1
    estimate = random_sim3(rng) * perturbed
    ate = g3ar.compute_ate(estimate, OCTAHEDRON)
    s = 6 / 6.04
    a, b = 1 - s, np.sqrt((1 - s) ** 2 + (0.1 * s) ** 2)
    assert ate.rmse == pytest.approx(np.sqrt((2 * a * a + 4 * b * b) / 6), rel=1e-9)
    assert ate.mean == pytest.approx((2 * a + 4 * b) / 6, rel=1e-9)
    assert ate.median == pytest.approx(b, rel=1e-9)


def test_chamfer_l1_brute_force(rng):
    a = rng.normal(size=(400, 3))
    b = rng.normal(size=(300, 3)) + 0.1
    distances = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    chamfer = g3ar.compute_chamfer_l1(a, b)
    assert chamfer.accuracy == pytest.approx(distances.min(axis=1).mean(), rel=1e-12)
    assert chamfer.completeness == pytest.approx(distances.min(axis=0).mean(), rel=1e-12)
    assert chamfer.chamfer_l1 == pytest.approx(0.5 * (chamfer.accuracy + chamfer.completeness))


def test_evaluation_json(tmp_path):
    scene = g3ar.make_synthetic_chunks(g3ar.SyntheticChunksOptions(seed=9, rotation_noise_deg=0.2,
                                                                    translation_noise=0.2))
    graph = g3ar.ChunkGraph(scene.chunks, scene.graph)
    result = g3ar.ChunkAssembler().assemble(scene.chunks, graph, g3ar.build_alignment_forest(graph),
                                            scene.predictions)
    evaluation = g3ar.evaluate_poses(result.reconstruction, scene.ground_truth)
    assert 0 < evaluation.ate_rmse < 2.0
    g3ar.write_evaluation_json(tmp_path / "eval.json", evaluation)
    data = json.loads((tmp_path / "eval.json").read_text())
    assert data["coverage"] == 1.0
    assert data["ate"]["rmse"] == pytest.approx(evaluation.ate_rmse)
    assert data["num_registered"] == len(scene.ground_truth)
