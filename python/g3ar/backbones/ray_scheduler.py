"""Chunk inference spread over a Ray cluster (or a local Ray instance): the same policy as the C++
ChunkScheduler (chunks by decreasing image count, each to the first free worker; one retry,
failed chunks reported, the run goes on), with one Ray actor per device holding its own backbone.

Workers read the images from ``dataset`` (a path every node can reach) and write each prediction
to ``out_dir`` (likewise shared), the way a workspace collects predictions from other machines;
the driver loads them back.
"""
import collections
import pathlib
import time
from dataclasses import dataclass, field
from typing import Callable, List, Optional, Sequence

from .. import _core
from . import require


@dataclass
class RayChunkRecord:
    chunk_id: int
    num_images: int
    worker: int
    attempts: int = 0
    seconds: float = 0.0
    succeeded: bool = False
    error: str = ""
    path: str = ""


@dataclass
class RayRunResult:
    predictions: List[_core.ChunkPrediction] = field(default_factory=list)
    records: List[RayChunkRecord] = field(default_factory=list)
    failed: List[int] = field(default_factory=list)
    seconds: float = 0.0


class _Worker:
    def __init__(self, dataset: str, make_backbone: Callable[[], _core.Backbone]):
        import g3ar
        self.images = g3ar.ImageCollection.from_dataset(dataset)
        self.backbone = make_backbone()

    def predict(self, chunk_id: int, core: Sequence[int], members: Sequence[int], path: str) -> float:
        import g3ar
        start = time.perf_counter()
        chunk = g3ar.Chunk()
        chunk.chunk_id = chunk_id
        chunk.core_images = list(core)
        chunk.members = list(members)
        prediction = self.backbone.predict(self.images, chunk)
        g3ar.check_prediction_for_chunk(prediction, chunk)
        prediction.save(path)
        return time.perf_counter() - start


def run_chunks_on_ray(dataset, chunks: Sequence[_core.Chunk], make_backbone: Callable[[], _core.Backbone], out_dir,
                      num_workers: int = 1, worker_options: Optional[dict] = None, max_attempts: int = 2,
                      address: Optional[str] = None) -> RayRunResult:
    """Runs ``chunks`` on ``num_workers`` Ray actors, each built with ``worker_options`` (e.g.
    ``{"num_gpus": 1}``, one GPU each) and holding ``make_backbone()``. Connects to ``address``
    (or starts a local instance) when Ray is not initialised yet."""
    ray = require("ray", "ray")
    if max_attempts < 1 or num_workers < 1:
        raise ValueError("run_chunks_on_ray needs num_workers >= 1 and max_attempts >= 1")
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    actor = ray.remote(_Worker)
    workers = [actor.options(**(worker_options or {})).remote(str(dataset), make_backbone) for _ in range(num_workers)]
    records = [RayChunkRecord(c.chunk_id, len(c.members), -1) for c in chunks]

    def submit(worker: int, index: int):
        return _submit(workers[worker], chunks[index], out)

    for index, (worker, attempts, value, error) in enumerate(
            run_largest_first(ray, num_workers, [len(c.members) for c in chunks], submit, max_attempts)):
        record = records[index]
        record.worker, record.attempts = worker, attempts
        if error is None:
            record.seconds = value
            record.succeeded = True
            record.path = str(_path(out, chunks[index]))
        else:
            record.error = error
    result = RayRunResult(records=records)
    for chunk, record in zip(chunks, records):
        if record.succeeded:
            result.predictions.append(_core.ChunkPrediction.load(record.path))
        else:
            result.failed.append(chunk.chunk_id)
    result.seconds = time.perf_counter() - start
    for w in workers:
        ray.kill(w)
    return result


def run_largest_first(ray, num_workers: int, sizes: Sequence[int], submit: Callable[[int, int], object],
                      max_attempts: int, cancelled: Optional[Callable[[], bool]] = None) -> List[tuple]:
    """The ChunkScheduler policy on Ray actors: items by decreasing ``sizes``, each to the first of
    ``num_workers`` workers that is free (one item in flight per worker; ``submit(worker, item)``
    returns the call's object ref). An item that raises, or whose actor died, is tried again on
    its worker (an actor made with ``max_restarts`` comes back) up to ``max_attempts`` times in all.
    Once ``cancelled()`` is true no further item starts. Returns per item ``(worker, attempts,
    value, error)``: error None on success, the last line of the last failure otherwise;
    attempts 0 (worker -1) for an item never started."""
    queue = collections.deque(sorted(range(len(sizes)), key=lambda k: -sizes[k]))
    outcome = [(-1, 0, None, "not started")] * len(sizes)
    attempts = [0] * len(sizes)
    pending = {}

    def start(worker: int, index: int) -> None:
        attempts[index] += 1
        pending[submit(worker, index)] = (worker, index)

    def next_for(worker: int) -> None:
        if queue and not (cancelled is not None and cancelled()):
            start(worker, queue.popleft())

    for w in range(min(num_workers, len(queue))):
        next_for(w)
    while pending:
        done, _ = ray.wait(list(pending), num_returns=1)
        worker, index = pending.pop(done[0])
        try:
            outcome[index] = (worker, attempts[index], ray.get(done[0]), None)
        except Exception as error:  # noqa: BLE001 - an item's failure is reported, not raised
            text = str(error).strip()
            outcome[index] = (worker, attempts[index], None, text.splitlines()[-1] if text else repr(error))
            if attempts[index] < max_attempts:
                start(worker, index)
                continue
        next_for(worker)
    return outcome


def _path(out: pathlib.Path, chunk) -> pathlib.Path:
    return out / f"chunk_{chunk.chunk_id:05d}.g3p"


def _submit(worker, chunk, out: pathlib.Path):
    return worker.predict.remote(chunk.chunk_id, list(chunk.core_images), list(chunk.members), str(_path(out, chunk)))
