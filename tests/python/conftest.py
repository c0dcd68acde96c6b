import os

import numpy as np
import pytest

import g3ar

SHARED_DATA = os.path.join(os.path.dirname(__file__), "..", "..", "..", "shared", "data")


@pytest.fixture(scope="session")
def brighton(tmp_path_factory):
    """g3ar.Pipeline run on the real brighton_beach photos (18 DJI images, GPS), fast preset: ~5 s."""
    dataset = os.path.join(SHARED_DATA, "brighton_beach")
    if not os.path.isdir(dataset):
        pytest.skip("shared data not available")
    workspace = tmp_path_factory.mktemp("brighton") / "ws"
    pipeline = g3ar.Pipeline(workspace, dataset, g3ar.PipelineOptions.preset_options("fast"))
    pipeline.run()
    return pipeline, workspace


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return g3ar.Rigid3d.from_quat_wxyz(q, np.zeros(3)).rotation


def random_sim3(rng, max_log_scale=1.5, translation=10.0):
    return g3ar.Sim3d(float(np.exp(rng.uniform(-max_log_scale, max_log_scale))),
                      random_rotation(rng), rng.normal(scale=translation, size=3))


def rotation_error_deg(a, b):
    cos = (np.trace(a.T @ b) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


@pytest.fixture
def rng():
    return np.random.default_rng(0)
