"""The graph stage on a Ray cluster (docs/distributed.md).

``RayGraphExecutor`` is a ``g3ar.GraphExecutor``: the pipeline's graph build hands it the feature
extraction (batches of images) and each verification round (batches of pairs, in pair-key order so
that a task loads few images); Ray tasks run them on any node, each on its own
``Pipeline.open(workspace)``. Features go through the workspace folder (every node must see it,
as for chunk inference on Ray), verification results through Ray's object store (encoded bytes).
The rounds, retrieval and the graph itself stay with the driver, so the graph is the one a local
run builds::

    executor = g3ar.distributed.RayGraphExecutor("ws", address="auto")
    pipeline.use_graph_executor(executor)
    pipeline.graph()
    executor.steps        # per step: tasks, wall seconds, task seconds, failures

or ``python -m g3ar run DATASET --workspace WS --executor ray --ray-address ADDR``.

A task whose worker dies (a node lost) or that raises is run again, on any node; one that fails
``max_attempts`` times fails the graph stage with an error naming its images or pairs (nothing
goes missing from the graph).

``RayInferenceExecutor`` is a ``g3ar.InferenceExecutor``: the pipeline's inference hands it the
chunks without a valid prediction; Ray actors (one backbone each, on its own
``Pipeline.open(workspace)``) predict them largest first, each saving its prediction into the
workspace (``Pipeline.predict_chunk_to``), and the driver records them as a local run does::

    pipeline.use_inference_executor(g3ar.distributed.RayInferenceExecutor("ws", num_workers=4,
                                                                          worker_options={"num_gpus": 1}))

A chunk that raises, or whose actor dies, is tried again (the actor is restarted, on any node);
one that fails ``max_attempts`` times is reported as failed and the run goes on, as with local
workers.
"""
import os
import pathlib
import time
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence

from . import _core

__all__ = ["RayGraphExecutor", "GraphStepRecord", "RayInferenceExecutor", "make_graph_executor",
           "make_inference_executor"]

# One Pipeline per workspace in each worker process (opening one reads the images' metadata).
_PIPELINES: Dict[str, "_core.Pipeline"] = {}


def _connect(ray, address: Optional[str]):
    """Ray, connected to ``address`` (else $RAY_ADDRESS, else a local instance) unless it already is."""
    if not ray.is_initialized():
        ray.init(address=address or os.environ.get("RAY_ADDRESS") or None, include_dashboard=False,
                 log_to_driver=False)
    return ray


def _worker_pipeline(workspace: str, threads: int):
    pipeline = _PIPELINES.get(workspace)
    if pipeline is None:
        if threads > 0:
            _core.set_thread_limit(threads)
        pipeline = _PIPELINES[workspace] = _core.Pipeline.open(workspace)
    return pipeline


def _extract_task(workspace: str, image_ids: List[int], threads: int, hook):
    if hook is not None:
        hook("features", image_ids)
    start = time.perf_counter()
    _core.extract_image_features(_worker_pipeline(workspace, threads), image_ids)
    return time.perf_counter() - start, b""


def _verify_task(workspace: str, pairs: List[tuple], threads: int, hook):
    if hook is not None:
        hook("verify", pairs)
    start = time.perf_counter()
    encoded = _core.verify_pairs_encoded(_worker_pipeline(workspace, threads), pairs)
    return time.perf_counter() - start, encoded


@dataclass
class GraphStepRecord:
    """One step of the graph build on Ray."""
    step: str
    tasks: int = 0
    items: int = 0                # images or pairs
    wall_seconds: float = 0.0     # submit to last result
    task_seconds: float = 0.0     # the tasks' own compute, summed
    failed: List[str] = field(default_factory=list)


class RayGraphExecutor(_core.GraphExecutor):
    """Runs the graph stage's tasks on Ray (connects to ``address`` or starts a local instance when
    Ray is not initialised). ``threads_per_task`` caps each worker's g3ar threads (match the
    task's ``num_cpus``). ``task_hook(kind, items)``, run in the worker before each task, is for
    fault-injection tests."""

    def __init__(self, workspace, address: Optional[str] = None, images_per_task: int = 16,
                 pairs_per_task: int = 256, max_attempts: int = 2, num_cpus: float = 1,
                 threads_per_task: int = 1, task_hook: Optional[Callable] = None):
        super().__init__()
        from .backbones import require
        self._ray = require("ray", "ray")
        if images_per_task < 1 or pairs_per_task < 1 or max_attempts < 1:
            raise ValueError("RayGraphExecutor needs images_per_task, pairs_per_task and max_attempts >= 1")
        self.workspace = str(pathlib.Path(workspace).resolve())
        self.address = address
        self.images_per_task = images_per_task
        self.pairs_per_task = pairs_per_task
        self.max_attempts = max_attempts
        self.num_cpus = num_cpus
        self.threads_per_task = threads_per_task
        self.task_hook = task_hook
        self.steps: List[GraphStepRecord] = []

    def _connect(self):
        return _connect(self._ray, self.address)

    def _run(self, step: str, function, batches: Sequence[list], describe: Callable[[list], str]) -> List[bytes]:
        ray = self._connect()
        record = GraphStepRecord(step, tasks=len(batches), items=sum(len(b) for b in batches))
        remote = ray.remote(function).options(num_cpus=self.num_cpus, max_retries=self.max_attempts - 1,
                                              retry_exceptions=True)
        start = time.perf_counter()
        refs = [remote.remote(self.workspace, batch, self.threads_per_task, self.task_hook) for batch in batches]
        outputs: List[bytes] = [b""] * len(batches)
        errors = []
        for index, ref in enumerate(refs):
            try:
                seconds, data = ray.get(ref)
                record.task_seconds += seconds
                outputs[index] = data
            except Exception as error:  # noqa: BLE001 - every failed task is named, then the step fails
                text = str(error).strip()
                line = [s for s in text.splitlines() if s.strip()][-1] if text else repr(error)
                record.failed.append(describe(batches[index]))
                errors.append(f"{describe(batches[index])}: {line}")
        record.wall_seconds = time.perf_counter() - start
        self.steps.append(record)
        if errors:
            raise RuntimeError(f"graph step '{step}' on Ray: {len(errors)} of {len(batches)} tasks failed "
                               f"{self.max_attempts} times: " + "; ".join(errors[:5]) +
                               (f"; and {len(errors) - 5} more" if len(errors) > 5 else ""))
        return outputs

    def extract_features(self, tasks):
        images = tasks.images
        n = len(images)
        batches = [list(range(b, min(n, b + self.images_per_task))) for b in range(0, n, self.images_per_task)]

        def describe(batch):
            return "images " + ", ".join(images.image(i).name for i in batch)

        self._run("features", _extract_task, batches, describe)

    def verify(self, tasks, round, pairs, label):
        if not pairs:
            return []
        images = tasks.images
        order = sorted(range(len(pairs)), key=lambda k: (min(pairs[k].image_id1, pairs[k].image_id2),
                                                          max(pairs[k].image_id1, pairs[k].image_id2)))
        slices = [order[b:b + self.pairs_per_task] for b in range(0, len(order), self.pairs_per_task)]
        batches = [[pairs[k].as_tuple() for k in s] for s in slices]

        def describe(batch):
            shown = ", ".join(f"({images.image(a).name}, {images.image(b).name})" for a, b, _ in batch[:3])
            return f"pairs {shown}" + (f" and {len(batch) - 3} more" if len(batch) > 3 else "")

        outputs = self._run(f"round {round} ({label})", _verify_task, batches, describe)
        results = [None] * len(pairs)
        for indices, data in zip(slices, outputs):
            for k, result in zip(indices, _core.decode_verifications(data, [pairs[k] for k in indices])):
                results[k] = result
        return results


class _InferenceWorker:
    """A Ray actor: one ``Pipeline.open(workspace)`` and its backbone (a ``python:`` spec built
    here, the library's own by the pipeline on first use)."""

    def __init__(self, workspace: str, threads: int, task_hook):
        if threads > 0:
            _core.set_thread_limit(threads)
        self.pipeline = _core.Pipeline.open(workspace)
        spec = self.pipeline.options.backbone.spec
        if spec.startswith("python:"):
            from .__main__ import make_backbones
            self.pipeline.use_backbones(make_backbones(spec, 1))
        self.task_hook = task_hook

    def predict(self, chunk_id: int, core: List[int], members: List[int], path: str) -> dict:
        if self.task_hook is not None:
            self.task_hook("infer", chunk_id)
        chunk = _core.Chunk()
        chunk.chunk_id, chunk.core_images, chunk.members = chunk_id, list(core), list(members)
        return self.pipeline.predict_chunk_to(chunk, path)


@dataclass
class InferenceRunRecord:
    """One ``predict`` call of a RayInferenceExecutor."""
    chunks: int = 0
    workers: int = 0
    wall_seconds: float = 0.0     # actors started to last result
    task_seconds: float = 0.0     # the chunks' own prediction time, summed
    failed: List[int] = field(default_factory=list)


class RayInferenceExecutor(_core.InferenceExecutor):
    """Predicts chunks on ``num_workers`` Ray actors (default: one per GPU of the cluster with
    ``num_gpus=1`` each, else one per node), each made with ``worker_options`` (e.g.
    ``{"num_gpus": 1}``) and running ``threads_per_worker`` g3ar threads (0: the node's cores).
    Connects to ``address`` (or starts a local instance) when Ray is not initialised.
    ``task_hook("infer", chunk_id)``, run in the actor before each chunk, is for fault-injection
    tests."""

    def __init__(self, workspace, address: Optional[str] = None, num_workers: Optional[int] = None,
                 worker_options: Optional[dict] = None, max_attempts: int = 2, threads_per_worker: int = 0,
                 task_hook: Optional[Callable] = None):
        super().__init__()
        from .backbones import require
        self._ray = require("ray", "ray")
        if max_attempts < 1 or (num_workers is not None and num_workers < 1):
            raise ValueError("RayInferenceExecutor needs num_workers >= 1 and max_attempts >= 1")
        self.workspace = str(pathlib.Path(workspace).resolve())
        self.address = address
        self.num_workers = num_workers
        self.worker_options = worker_options
        self.max_attempts = max_attempts
        self.threads_per_worker = threads_per_worker
        self.task_hook = task_hook
        self.runs: List[InferenceRunRecord] = []

    def _workers_and_options(self, ray):
        options = {"num_cpus": 1, **(self.worker_options or {})}
        if self.num_workers is not None:
            return self.num_workers, options
        gpus = int(ray.cluster_resources().get("GPU", 0))
        if gpus > 0 and "num_gpus" not in options:
            return gpus, {**options, "num_gpus": 1}
        return max(1, len([n for n in ray.nodes() if n.get("Alive")])), options

    def predict(self, workspace, tasks, cancelled):
        from .backbones.ray_scheduler import run_largest_first
        ray = _connect(self._ray, self.address)
        tasks = list(tasks)
        record = InferenceRunRecord(chunks=len(tasks))
        if not tasks:
            self.runs.append(record)
            return []
        count, options = self._workers_and_options(ray)
        count = min(count, len(tasks))
        record.workers = count
        start = time.perf_counter()
        actor = ray.remote(_InferenceWorker).options(max_restarts=self.max_attempts, max_task_retries=0, **options)
        workers = [actor.remote(self.workspace, self.threads_per_worker, self.task_hook) for _ in range(count)]
        chunks = [t.chunk for t in tasks]
        paths = [t.path for t in tasks]

        def submit(worker: int, index: int):
            chunk = chunks[index]
            return workers[worker].predict.remote(chunk.chunk_id, list(chunk.core_images), list(chunk.members),
                                                  paths[index])

        try:
            results = run_largest_first(ray, count, [len(c.members) for c in chunks], submit, self.max_attempts,
                                        cancelled)
        finally:
            for w in workers:
                ray.kill(w)
        outcomes = []
        for chunk, (worker, attempts, value, error) in zip(chunks, results):
            if error is None:
                value = dict(value, device=worker, attempts=attempts)
                record.task_seconds += value["seconds"]
                outcomes.append(_core.InferenceOutcome(**value))
            else:
                if attempts > 0:
                    record.failed.append(chunk.chunk_id)
                outcomes.append(_core.InferenceOutcome(chunk_id=chunk.chunk_id, num_images=len(chunk.members),
                                                       device=max(worker, 0), attempts=attempts,
                                                       error=error if attempts > 0 else ""))
        record.wall_seconds = time.perf_counter() - start
        self.runs.append(record)
        return outcomes


# Executors made for the command line must outlive the C++ run that uses them.
_alive = []


def make_graph_executor(name: str, workspace: str, address: str):
    """The command line's ``--executor NAME`` (``python -m g3ar``)."""
    if name != "ray":
        raise ValueError(f"--executor {name}: unknown (local | ray)")
    executor = RayGraphExecutor(workspace, address=address or None)
    _alive.append(executor)
    return executor


def make_inference_executor(name: str, workspace: str, address: str, backbone):
    """The command line's ``--executor NAME`` for inference (``python -m g3ar``); ``backbone`` is
    the run's BackboneStageOptions (a ``python:`` factory is checked here, built on the workers)."""
    if name != "ray":
        raise ValueError(f"--executor {name}: unknown (local | ray)")
    if backbone.spec.startswith("python:"):
        from .__main__ import backbone_factory
        backbone_factory(backbone.spec)
    executor = RayInferenceExecutor(workspace, address=address or None,
                                    num_workers=backbone.num_workers if backbone.num_workers > 0 else None)
    _alive.append(executor)
    return executor
