"""Chunk inference on a local Ray instance: the largest chunks first to free workers, one retry,
failures reported."""
import functools
import pathlib

import pytest

ray = pytest.importorskip("ray")

import g3ar  # noqa: E402
from g3ar.backbones.ray_scheduler import run_chunks_on_ray  # noqa: E402
from test_scheduler import FlakyBackbone  # noqa: E402


@pytest.fixture(scope="module")
def local_ray():
    # Workers import the backbone's module (test_scheduler) by name, as a user's workers import theirs.
    here = str(pathlib.Path(__file__).parent)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, runtime_env={"env_vars": {"PYTHONPATH": here}})
    yield
    ray.shutdown()


def test_chunks_run_on_ray_workers_with_retry_and_isolation(local_ray, tmp_path):
    (tmp_path / "ds" / "images" / "f").mkdir(parents=True)
    for k in range(32):
        (tmp_path / "ds" / "images" / "f" / f"{k:02d}.jpg").write_bytes(b"")  # names only: the stand-in reads none
    chunks = []
    for k, (first, size) in enumerate([(0, 12), (12, 6), (18, 9), (27, 5)]):
        chunk = g3ar.Chunk()
        chunk.chunk_id = k
        chunk.core_images = chunk.members = list(range(first, first + size))
        chunks.append(chunk)
    # Chunk 2 fails once (its retry succeeds), chunk 3 always.
    make = functools.partial(FlakyBackbone, "ray", {2: 1, 3: 99})
    result = run_chunks_on_ray(tmp_path / "ds", chunks, make, tmp_path / "predictions", num_workers=2)
    assert result.failed == [3], [r.error for r in result.records]
    assert [p.chunk_id for p in result.predictions] == [0, 1, 2]
    records = {r.chunk_id: r for r in result.records}
    # By decreasing size {12, 9, 6, 5}: 12 starts on worker 0, 9 on worker 1, the others go to
    # whichever is free first (chunk 2's retry stays on worker 1).
    assert (records[0].worker, records[2].worker) == (0, 1)
    assert {records[1].worker, records[3].worker} <= {0, 1}
    assert records[2].attempts == 2 and records[2].succeeded
    assert records[3].attempts == 2 and not records[3].succeeded and "device lost on chunk 3" in records[3].error
    for p, chunk in zip(result.predictions, chunks):
        g3ar.check_prediction_for_chunk(p, chunk)
        assert pathlib.Path(records[p.chunk_id].path).is_file()
