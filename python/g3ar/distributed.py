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
"""
import os
import pathlib
import time
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence

from . import _core

__all__ = ["RayGraphExecutor", "GraphStepRecord", "make_graph_executor"]

# One Pipeline per workspace in each worker process (opening one reads the images' metadata).
_PIPELINES: Dict[str, "_core.Pipeline"] = {}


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

    def __init__(self, workspace, address: Optional[str] = None, images_per_task: int = 8,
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
        ray = self._ray
        if not ray.is_initialized():
            ray.init(address=self.address or os.environ.get("RAY_ADDRESS") or None, include_dashboard=False,
                     log_to_driver=False)
        return ray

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


# Executors made for the command line must outlive the C++ run that uses them.
_alive = []


def make_graph_executor(name: str, workspace: str, address: str):
    """The command line's ``--executor NAME`` (``python -m g3ar``)."""
    if name != "ray":
        raise ValueError(f"--executor {name}: unknown (local | ray)")
    executor = RayGraphExecutor(workspace, address=address or None)
    _alive.append(executor)
    return executor
