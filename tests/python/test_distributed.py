"""The graph stage and chunk inference distributed: on a local two-node Ray cluster (``ray start
--head`` and ``ray start --address`` on 127.0.0.1, one CPU each) and the graph by shards through
files, against a local run: the same edges, weights, matches, predictions and exports; a lost
worker's task retried, a task failing twice named (graph) or reported (inference)."""
import json
import os
import pathlib
import shutil
import socket
import subprocess
import sys

import numpy as np
import pytest

import g3ar

HERE = pathlib.Path(__file__).parent


def _colmap_text(folder):
    """cameras (id -> parameters), images (name -> quaternion, translation, camera), point count."""
    def rows(name):
        return [line.split() for line in (folder / name).read_text().splitlines() if line and line[0] != "#"]

    cameras = {r[0]: np.array([float(v) for v in r[2:]]) for r in rows("cameras.txt")}
    image_rows = rows("images.txt")
    images = {r[9]: np.array([float(v) for v in r[1:9]]) for r in image_rows[0::2]}
    return {"cameras": cameras, "images": images, "points": len(rows("points3D.txt"))}


def _graph_signature(folder):
    result = g3ar.load_graph_build_result(folder)
    edges = [(e.image_id1, e.image_id2, int(e.kind), e.num_inliers, e.coverage, e.weight) for e in result.graph.edges]
    attempts = [(a.image_id1, a.image_id2, int(a.kind), a.num_matches, a.num_inliers, a.weight)
                for a in result.attempts]
    return edges, attempts, result.weak_pairs, result.track_matches()


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("distributed")
    g3ar.synth.make_scene("tiny", seed=1, out=root / "ds")
    options = g3ar.PipelineOptions.preset_options("fast")
    local = g3ar.Pipeline(root / "local", root / "ds", options)
    local.run()
    local.export(g3ar.ExportFormat.colmap_text, root / "local" / "colmap")
    return root, options


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def two_node_cluster(tmp_path_factory):
    ray = pytest.importorskip("ray")
    ray_bin = shutil.which("ray", path=str(pathlib.Path(sys.executable).parent)) or shutil.which("ray")
    if ray_bin is None:
        pytest.skip("the ray command is not installed")
    if ray.is_initialized():
        ray.shutdown()
    port = _free_port()
    temp = tmp_path_factory.mktemp("ray")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]),
               RAY_USAGE_STATS_ENABLED="0")
    common = ["--num-cpus=1", "--disable-usage-stats"]
    subprocess.run([ray_bin, "start", "--head", f"--port={port}", "--node-ip-address=127.0.0.1",
                    "--include-dashboard=false", f"--temp-dir={temp}", *common],
                   check=True, env=env, capture_output=True)
    address = f"127.0.0.1:{port}"
    try:
        subprocess.run([ray_bin, "start", f"--address={address}", "--node-ip-address=127.0.0.1", *common],
                       check=True, env=env, capture_output=True)
        ray.init(address=address, log_to_driver=False,
                 runtime_env={"env_vars": {"PYTHONPATH": str(HERE)}})
        assert len([n for n in ray.nodes() if n["Alive"]]) == 2
        yield address, env
    finally:
        if ray.is_initialized():
            ray.shutdown()
        subprocess.run([ray_bin, "stop", "--force"], env=env, capture_output=True)


def test_graph_on_a_two_node_ray_cluster_equals_the_local_run(tiny, two_node_cluster, tmp_path):
    root, options = tiny
    address, _ = two_node_cluster
    from g3ar.distributed import RayGraphExecutor

    pipeline = g3ar.Pipeline(tmp_path / "ray", root / "ds", options)
    executor = RayGraphExecutor(tmp_path / "ray", images_per_task=5, pairs_per_task=40)
    pipeline.use_graph_executor(executor)
    pipeline.run()
    assert _graph_signature(tmp_path / "ray" / "graph") == _graph_signature(root / "local" / "graph")
    # Every image and pair went through the tasks, and both nodes took part.
    assert executor.steps[0].step == "features" and executor.steps[0].items == len(pipeline.images())
    assert sum(s.items for s in executor.steps[1:]) == pipeline.graph().stats.pairs_tried
    assert all(not s.failed for s in executor.steps)
    # The rest of the pipeline on that graph: the same COLMAP model (the merge and the bundle
    # adjustment sum in thread order: two local runs differ by ~1e-13 too).
    pipeline.export(g3ar.ExportFormat.colmap_text, tmp_path / "ray" / "colmap")
    ray_model, local_model = _colmap_text(tmp_path / "ray" / "colmap"), _colmap_text(root / "local" / "colmap")
    assert ray_model.keys() == local_model.keys() and len(ray_model["images"]) == len(pipeline.images())
    for part in ("cameras", "images"):
        assert ray_model[part].keys() == local_model[part].keys()
        for key, values in ray_model[part].items():
            np.testing.assert_allclose(values, local_model[part][key], rtol=1e-9, atol=1e-9)
    assert ray_model["points"] == local_model["points"]


def lose_worker_once(marker_dir):
    """A task hook: the worker of the first features task exits (a node lost) on its first attempt."""
    def hook(kind, items):
        marker = pathlib.Path(marker_dir) / "worker_lost.txt"
        if kind == "features" and 0 in items and not marker.exists():
            marker.write_text("lost")
            os._exit(1)
    return hook


def fail_pair(image_id):
    """A task hook: every task verifying a pair with `image_id` raises, on every attempt."""
    def hook(kind, items):
        if kind == "verify" and any(image_id in (a, b) for a, b, _ in items):
            raise RuntimeError(f"injected failure at image {image_id}")
    return hook


def test_ray_retries_a_lost_worker_and_names_a_task_that_fails_twice(tiny, two_node_cluster, tmp_path):
    root, options = tiny
    from g3ar.distributed import RayGraphExecutor

    pipeline = g3ar.Pipeline(tmp_path / "lost", root / "ds", options)
    executor = RayGraphExecutor(tmp_path / "lost", images_per_task=8, task_hook=lose_worker_once(tmp_path))
    pipeline.use_graph_executor(executor)
    pipeline.graph()
    assert (tmp_path / "worker_lost.txt").read_text() == "lost"  # a worker did exit mid-task
    assert _graph_signature(tmp_path / "lost" / "graph") == _graph_signature(root / "local" / "graph")

    failing = g3ar.Pipeline(tmp_path / "failing", root / "ds", options)
    failing.use_graph_executor(RayGraphExecutor(tmp_path / "failing", pairs_per_task=30, task_hook=fail_pair(3)))
    with pytest.raises(RuntimeError) as raised:
        failing.graph()
    message = str(raised.value)
    name = failing.images().image(3).name
    assert "failed 2 times" in message and name in message and "injected failure at image 3" in message
    # Nothing recorded: the next run builds the graph again.
    assert not (tmp_path / "failing" / "graph" / "matches.g3m").exists()


def test_cli_executor_ray_builds_the_local_graph(tiny, two_node_cluster, tmp_path):
    root, _ = tiny
    address, env = two_node_cluster
    done = subprocess.run([sys.executable, "-m", "g3ar", "run", str(root / "ds"), "--workspace", str(tmp_path / "ws"),
                           "--preset", "fast", "--until", "graph", "--executor", "ray", "--ray-address", address,
                           "-q"], capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stderr
    assert _graph_signature(tmp_path / "ws" / "graph") == _graph_signature(root / "local" / "graph")
    native = subprocess.run([sys.executable, "-m", "g3ar", "run", str(root / "ds"), "--workspace",
                             str(tmp_path / "ws2"), "--ray-address", address, "-q"], capture_output=True, text=True)
    assert native.returncode == 1 and "--ray-address needs --executor ray" in native.stderr


def _chunked(options):
    """Several chunks of tiny's 67 images, so that both nodes predict some."""
    options = g3ar.PipelineOptions.from_json(options.to_json())
    options.chunking.partition_budget = 18
    options.chunking.chunk_budget = 26
    return options


def fail_chunk_once(marker_dir, chunk_id, lose_worker):
    """A task hook: the first attempt at `chunk_id` raises, or its actor's process exits (a node lost)."""
    def hook(kind, item):
        marker = pathlib.Path(marker_dir) / f"chunk_{chunk_id}_failed.txt"
        if kind == "infer" and item == chunk_id and not marker.exists():
            marker.write_text("failed")
            if lose_worker:
                os._exit(1)
            raise RuntimeError(f"injected failure at chunk {chunk_id}")
    return hook


def fail_chunk_always(chunk_id):
    def hook(kind, item):
        if kind == "infer" and item == chunk_id:
            raise RuntimeError(f"injected failure at chunk {chunk_id}")
    return hook


def test_inference_on_a_two_node_ray_cluster_equals_the_local_run(tiny, two_node_cluster, tmp_path):
    root, options = tiny
    from g3ar.distributed import RayInferenceExecutor

    options = _chunked(options)
    options.backbone.spec = "simulated:pi3"
    local = g3ar.Pipeline(tmp_path / "local", root / "ds", options)
    local.run()
    # Both executors: the graph and every chunk on the cluster; a lost actor's chunk is retried.
    pipeline = g3ar.Pipeline(tmp_path / "ray", root / "ds", options)
    pipeline.use_graph_executor(g3ar.distributed.RayGraphExecutor(tmp_path / "ray"))
    executor = RayInferenceExecutor(tmp_path / "ray", task_hook=fail_chunk_once(tmp_path, 1, lose_worker=True))
    pipeline.use_inference_executor(executor)
    pipeline.run()
    assert (tmp_path / "chunk_1_failed.txt").exists()
    chunks = len(pipeline.plan().chunks)
    assert chunks >= 4 and pipeline.predicted_chunks() == list(range(chunks))
    assert len(executor.runs) == 1 and executor.runs[0].workers == 2 and not executor.runs[0].failed
    records = {k: json.loads((tmp_path / "ray" / "predictions" / f"chunk_{k:05d}.json").read_text())
               for k in range(chunks)}
    expected = {k: json.loads((tmp_path / "local" / "predictions" / f"chunk_{k:05d}.json").read_text())
                for k in range(chunks)}
    assert {r["device"] for r in records.values()} == {0, 1}  # both nodes' actors predicted
    assert records[1]["attempts"] == 2 and all(records[k]["attempts"] == 1 for k in records if k != 1)
    for k in range(chunks):
        assert records[k]["fingerprint"] == expected[k]["fingerprint"]
        assert records[k]["registered"] == expected[k]["registered"]
        assert records[k]["backbone"] == expected[k]["backbone"]
    mine, theirs = pipeline.merge().reconstruction, local.merge().reconstruction
    assert [i.image_id for i in mine.images] == [i.image_id for i in theirs.images]
    for a, b in zip(mine.images, theirs.images):
        np.testing.assert_allclose(a.cam_from_world.translation, b.cam_from_world.translation, atol=1e-9)

    # A chunk that fails every attempt is reported and the run goes on (rescue takes its images).
    failing = g3ar.Pipeline(tmp_path / "failing", root / "ds", options)
    failing.use_inference_executor(RayInferenceExecutor(tmp_path / "failing", num_workers=2,
                                                        task_hook=fail_chunk_always(2)))
    summary = failing.infer()
    assert summary.failed == [2]
    record = next(r for r in summary.records if r.chunk_id == 2)
    assert record.attempts == 2 and "injected failure at chunk 2" in record.error
    assert summary.rescue_chunks and len(failing.merge().reconstruction.images) == len(failing.images())


def test_cli_executor_ray_runs_inference_with_a_python_backbone(tiny, two_node_cluster, tmp_path):
    root, options = tiny
    address, env = two_node_cluster
    options = _chunked(options)
    options.backbone.spec = "python:tiny_backbone.TinySimulated"
    (tmp_path / "options.json").write_text(options.to_json())
    done = subprocess.run([sys.executable, "-m", "g3ar", "run", str(root / "ds"), "--workspace", str(tmp_path / "ws"),
                           "--options", str(tmp_path / "options.json"), "--executor", "ray", "--ray-address", address,
                           "--no-export", "-q"], capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stderr
    records = [json.loads(p.read_text()) for p in sorted((tmp_path / "ws" / "predictions").glob("chunk_*.json"))]
    # Only Python builds a python: spec, so the workers' TinySimulated made these (named as the
    # simulator's predictions name themselves, as in a local run).
    assert len(records) >= 4 and {r["backbone"] for r in records} == {"simulated-pi3"}
    assert {r["device"] for r in records} == {0, 1}
    assert "67 of 67 images" in done.stdout or "67/67" in done.stdout, done.stdout
    # A python: backbone that does not import is refused before any work.
    bad = subprocess.run([sys.executable, "-m", "g3ar", "run", str(root / "ds"), "--workspace", str(tmp_path / "bad"),
                          "--backbone", "python:no_such_module.X", "--executor", "ray", "--ray-address", address, "-q"],
                         capture_output=True, text=True, env=env)
    assert bad.returncode == 1 and "no_such_module" in bad.stderr


def test_graph_shards_through_files_equal_the_local_run(tiny, tmp_path):
    root, _ = tiny
    g3ar_cli = [sys.executable, "-m", "g3ar"]
    ws = str(tmp_path / "ws")

    def cli(*args):
        return subprocess.run([*g3ar_cli, *args, "-q"], capture_output=True, text=True)

    assert cli("run", str(root / "ds"), "--workspace", ws, "--preset", "fast", "--until", "images").returncode == 0
    first = cli("graph", ws, "--gather")
    assert first.returncode == 3 and "no shard has run" in first.stdout
    # Shard 1 of 2 missing at gather time: refused with its number.
    assert cli("graph", ws, "--shard", "0/2").returncode == 0
    missing = cli("graph", ws, "--gather")
    assert missing.returncode == 3 and "missing: 1" in missing.stdout
    # A shard given with another count: refused.
    other = cli("graph", ws, "--shard", "1/3")
    assert other.returncode == 1 and "this shard is of 3" in other.stderr
    gathered = None
    for _ in range(6):
        for shard in ("1/2", "0/2"):
            done = cli("graph", ws, "--shard", shard)
            assert done.returncode == 0, done.stderr
        gathered = cli("graph", ws, "--gather")
        if gathered.returncode != 3:
            break
    assert gathered.returncode == 0, gathered.stdout + gathered.stderr
    assert _graph_signature(tmp_path / "ws" / "graph") == _graph_signature(root / "local" / "graph")
    assert not (tmp_path / "ws" / "graph" / "shards").exists()
    after = cli("graph", ws, "--shard", "0/2")
    assert after.returncode == 0 and "already built" in after.stdout
