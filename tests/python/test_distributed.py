"""The graph stage distributed: on a local two-node Ray cluster (``ray start --head`` and ``ray start
--address`` on 127.0.0.1, one CPU each) and by shards through files, against a local run: the same
edges, weights, matches and exports; a lost worker's task retried, a task failing twice named."""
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
