"""The graph stage on a local two-node Ray cluster (``ray start --head`` / ``ray start --address`` on
127.0.0.1, one CPU each) against the same stage run locally on as many threads, in one run: wall
seconds, the tasks' own seconds, and the scheduling overhead per step, (wall x CPUs - task
seconds) / task seconds. The graphs must be identical (checked). With ``--backbone SPEC`` chunk
inference too: two local workers against two Ray actors (RayInferenceExecutor, one thread each),
the same overhead, and the predictions' records compared.

    .venv/bin/python tests/benchmarks/bench_ray_graph.py --preset small --options fast
    .venv/bin/python tests/benchmarks/bench_ray_graph.py --data DATASET --options fast --backbone simulated:pi3
"""
import argparse
import os
import pathlib
import shutil
import socket
import subprocess
import sys
import tempfile
import time

import g3ar
import json

from g3ar.distributed import RayGraphExecutor, RayInferenceExecutor


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="small", help="synthetic survey preset (rendered once into --data)")
    parser.add_argument("--data", type=pathlib.Path, default=None, help="a dataset instead of rendering one")
    parser.add_argument("--options", default="fast", help="pipeline preset")
    parser.add_argument("--pairs-per-task", type=int, default=256)
    parser.add_argument("--images-per-task", type=int, default=16)
    parser.add_argument("--backbone", default="", help="also chunk inference with this backbone spec")
    args = parser.parse_args(argv)
    import ray

    root = pathlib.Path(tempfile.mkdtemp(prefix="g3ar_bench_ray_"))
    dataset = args.data
    if dataset is None:
        dataset = root / "ds"
        g3ar.synth.make_scene(args.preset, seed=0, out=dataset)
    options = g3ar.PipelineOptions.preset_options(args.options)
    cpus = 2

    options.num_threads = cpus
    if args.backbone:
        options.backbone.spec = args.backbone
        options.backbone.num_workers = cpus
    local = g3ar.Pipeline(root / "local", dataset, options)
    local.images()
    start = time.perf_counter()
    graph = local.graph()
    local_seconds = time.perf_counter() - start
    stats = graph.stats
    if args.backbone:
        local.plan()
        start = time.perf_counter()
        local_summary = local.infer()
        local_infer = time.perf_counter() - start

    ray_bin = shutil.which("ray", path=str(pathlib.Path(sys.executable).parent)) or "ray"
    port = _free_port()
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0")
    common = ["--num-cpus=1", "--disable-usage-stats", "--node-ip-address=127.0.0.1"]
    subprocess.run([ray_bin, "start", "--head", f"--port={port}", "--include-dashboard=false",
                    f"--temp-dir={root / 'ray'}", *common], check=True, env=env, capture_output=True)
    try:
        subprocess.run([ray_bin, "start", f"--address=127.0.0.1:{port}", *common], check=True, env=env,
                       capture_output=True)
        ray.init(address=f"127.0.0.1:{port}", log_to_driver=False)
        distributed = g3ar.Pipeline(root / "ray", dataset, options)
        distributed.images()
        executor = RayGraphExecutor(root / "ray", pairs_per_task=args.pairs_per_task,
                                    images_per_task=args.images_per_task)
        distributed.use_graph_executor(executor)
        start = time.perf_counter()
        distributed.graph()
        ray_seconds = time.perf_counter() - start
        if args.backbone:
            distributed.plan()
            inference = RayInferenceExecutor(root / "ray", num_workers=cpus, threads_per_worker=1)
            distributed.use_inference_executor(inference)
            start = time.perf_counter()
            ray_summary = distributed.infer()
            ray_infer = time.perf_counter() - start
    finally:
        ray.shutdown()
        subprocess.run([ray_bin, "stop", "--force"], env=env, capture_output=True)
    same = (root / "ray" / "graph" / "graph.g3g").read_bytes() == (root / "local" / "graph" / "graph.g3g").read_bytes()

    n = len(local.images())
    print(f"{n} images of {dataset}, preset {args.options}: {stats.pairs_tried} pairs verified, "
          f"{graph.graph.num_edges} edges; graphs identical: {same}")
    print(f"local, {cpus} threads: {local_seconds:.1f} s (features {stats.feature_seconds:.1f} s, "
          f"verification {stats.verification_seconds:.1f} s)")
    print(f"ray, 2 nodes x 1 CPU: {ray_seconds:.1f} s ({ray_seconds / local_seconds:.2f}x the local run)")
    print(f"{'step':<34} {'tasks':>6} {'items':>7} {'wall s':>8} {'task s':>8} {'overhead':>9} {'ms/task':>8}")
    total_wall = total_tasks = 0.0
    for s in executor.steps:
        overhead = (s.wall_seconds * cpus - s.task_seconds) / max(s.task_seconds, 1e-9)
        per_task = 1000 * (s.wall_seconds * cpus - s.task_seconds) / max(s.tasks, 1)
        total_wall += s.wall_seconds
        total_tasks += s.task_seconds
        print(f"{s.step:<34} {s.tasks:6d} {s.items:7d} {s.wall_seconds:8.2f} {s.task_seconds:8.2f} "
              f"{100 * overhead:8.1f}% {per_task:8.1f}")
    print(f"{'all steps':<34} {'':6} {'':7} {total_wall:8.2f} {total_tasks:8.2f} "
          f"{100 * (total_wall * cpus - total_tasks) / max(total_tasks, 1e-9):8.1f}%")
    print(f"driver (retrieval, candidates, building): {ray_seconds - total_wall:.2f} s")
    if args.backbone:
        def records(ws):
            return {p.name: {k: v for k, v in json.loads(p.read_text()).items()
                             if k in ("fingerprint", "registered", "backbone")}
                    for p in sorted((ws / "predictions").glob("chunk_*.json"))}
        same_predictions = records(root / "ray") == records(root / "local")
        run = inference.runs[-1]
        local_task = sum(r.seconds for r in local_summary.records)
        print(f"inference, {args.backbone}: {len(local_summary.records)} chunks; local {cpus} workers "
              f"{local_infer:.1f} s (chunks {local_task:.1f} s), ray {run.workers} actors {ray_infer:.1f} s "
              f"({ray_infer / local_infer:.2f}x; chunks {run.task_seconds:.1f} s, overhead "
              f"{100 * (run.wall_seconds * cpus - run.task_seconds) / max(run.task_seconds, 1e-9):.1f}%, "
              f"{1000 * (run.wall_seconds * cpus - run.task_seconds) / max(run.chunks, 1):.0f} ms a chunk); "
              f"failed {len(ray_summary.failed)}; records identical: {same_predictions}")
        same = same and same_predictions
    shutil.rmtree(root, ignore_errors=True)
    if not same:
        sys.exit("the Ray run differs from the local one")


if __name__ == "__main__":
    main()
