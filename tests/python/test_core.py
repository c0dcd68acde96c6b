import pickle

import numpy as np
import pytest

import g3ar
from conftest import random_rotation, random_sim3


def test_rigid_composition_inverse_and_points(rng):
    b_from_a = g3ar.Rigid3d(random_rotation(rng), [1.0, -2.0, 3.0])
    c_from_b = g3ar.Rigid3d(random_rotation(rng), [0.5, 0.0, -1.0])
    x = rng.normal(size=(5, 3))
    np.testing.assert_allclose((c_from_b * b_from_a) * x, c_from_b * (b_from_a * x), atol=1e-12)
    np.testing.assert_allclose(b_from_a.inverse() * (b_from_a * x), x, atol=1e-12)
    np.testing.assert_allclose(b_from_a.matrix() @ b_from_a.inverse().matrix(), np.eye(4), atol=1e-12)
    assert (b_from_a * np.array([0.0, 0.0, 0.0])).shape == (3,)


def test_quaternion_conventions():
    half = np.sqrt(0.5)
    r = g3ar.Rigid3d.from_quat_xyzw([0, 0, half, half], [0, 0, 0])  # 90 deg about z
    np.testing.assert_allclose(r.quat_wxyz, [half, 0, 0, half], atol=1e-12)
    np.testing.assert_allclose(r * np.array([1.0, 0, 0]), [0, 1, 0], atol=1e-12)
    with pytest.raises(ValueError, match="zero norm"):
        g3ar.Rigid3d.from_quat_wxyz([0, 0, 0, 0], [0, 0, 0])


def test_sim3_matrix_round_trip_and_pickle(rng):
    t = random_sim3(rng)
    back = g3ar.Sim3d.from_matrix(t.matrix())
    assert back.scale == pytest.approx(t.scale, rel=1e-12)
    np.testing.assert_allclose(back.matrix(), t.matrix(), atol=1e-9)
    np.testing.assert_allclose(pickle.loads(pickle.dumps(t)).matrix(), t.matrix(), atol=1e-12)
    with pytest.raises(ValueError, match="scale must be finite and > 0"):
        g3ar.Sim3d(-1.0, np.eye(3), [0, 0, 0])
    with pytest.raises(ValueError, match="not a rotation"):
        g3ar.Rigid3d(2 * np.eye(3), [0, 0, 0])


def test_camera_projection_round_trip():
    camera = g3ar.Camera.from_field_of_view(1600, 1200, 70.0)
    camera.k1 = -0.05
    pixel = camera.img_from_cam([2.0, -1.0, 10.0])
    np.testing.assert_allclose(camera.cam_from_img(pixel), [0.2, -0.1], atol=1e-12)
    assert camera.with_convention("half_centers").cx == pytest.approx(800.0)
    assert "fx=" in repr(camera)


def test_image_collection_from_manifest(tmp_path):
    (tmp_path / "images" / "a").mkdir(parents=True)
    for name in ["1.jpg", "2.jpg"]:
        (tmp_path / "images" / "a" / name).write_bytes(b"x")
    (tmp_path / "metadata.csv").write_text(
        "file,sequence,frame,lat,lon,alt,datetime\n"
        "a/2.jpg,f1,2,46.0,7.0,500,2024-01-01T00:00:01Z\n"
        "a/1.jpg,f1,1,46.1,7.1,510,2024-01-01T00:00:00Z\n")
    collection = g3ar.ImageCollection.from_dataset(tmp_path)
    assert len(collection) == 2
    first = collection.image(0)
    assert first.name == "a/1.jpg" and first.frame == 1
    assert first.gps.altitude == 510
    assert collection.image(1).timestamp - first.timestamp == pytest.approx(1.0)
    assert collection.label(1) == "1 (a/2.jpg)" and collection.label(7) == "7"
    (tmp_path / "metadata.csv").write_text("file\na/1.jpg\na/missing.jpg\n")
    with pytest.raises(ValueError, match="missing.jpg"):
        g3ar.ImageCollection.from_dataset(tmp_path)


def test_options_behave_like_dataclasses():
    options = g3ar.ChunkAssemblerOptions(pixel_stride=2, sim3={"delta": 0.3, "kernel": "cauchy"})
    assert options.sim3.delta == 0.3
    assert options.sim3.kernel == g3ar.RobustKernel.cauchy
    assert options.todict()["sim3"]["delta"] == 0.3
    assert "pixel_stride=2" in repr(options)
    assert g3ar.ChunkAssemblerOptions(**{**options.todict(), "sim3": options.sim3.todict()}) == options
    with pytest.raises(TypeError, match="no option 'stride'"):
        g3ar.ChunkAssemblerOptions(stride=3)
    with pytest.raises(ValueError, match="delta must be > 0"):
        g3ar.Sim3Solver(g3ar.Sim3SolverOptions(delta=0.0))


def test_cpp_logs_reach_python_logging(caplog):
    caplog.set_level("WARNING", logger="g3ar")
    scene = g3ar.make_synthetic_chunks(g3ar.SyntheticChunksOptions(seed=2))
    graph = g3ar.ChunkGraph(scene.chunks, scene.graph)
    forest = g3ar.build_alignment_forest(graph)
    g3ar.ChunkAssembler().assemble(scene.chunks, graph, forest, scene.predictions[1:])
    assert any("could not be placed" in r.getMessage() or "separate component" in r.getMessage()
               for r in caplog.records)


def test_package_ships_type_stubs():
    from pathlib import Path
    package = Path(g3ar.__file__).parent
    assert (package / "py.typed").exists()
    stub = (package / "_core.pyi").read_text()
    for name in ["class Sim3Solver", "class ChunkAssembler", "def evaluate_poses", "class ChunkPrediction"]:
        assert name in stub


def test_one_version_string_reaches_python_the_package_metadata_and_both_commands():
    """The version is written once, in CMakeLists.txt's project(): the bindings, the installed
    package's metadata, the native `g3ar --version` and the console script all say it."""
    import importlib.metadata
    import re
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    written = re.search(r"project\(g3ar VERSION ([0-9]+\.[0-9]+\.[0-9]+)", (root / "CMakeLists.txt").read_text())
    assert written, "CMakeLists.txt has no project(g3ar VERSION x.y.z)"
    assert g3ar.__version__ == written.group(1)
    assert importlib.metadata.version("g3ar") == written.group(1)
    scripts = [e for e in importlib.metadata.entry_points(group="console_scripts") if e.name == "g3ar"]
    assert [e.value for e in scripts] == ["g3ar.__main__:main"]
    script = Path(sys.executable).parent / "g3ar"
    assert script.is_file(), "pip install . puts the g3ar console script beside the interpreter"
    printed = subprocess.run([str(script), "--version"], capture_output=True, text=True)
    assert printed.returncode == 0 and written.group(1) in printed.stdout, printed
    native = root / "build" / "cpp" / "bin" / "g3ar"
    if native.exists():
        printed = subprocess.run([str(native), "--version"], capture_output=True, text=True)
        assert printed.returncode == 0 and printed.stdout.strip() == written.group(1), printed


def test_the_thread_limit_is_set_read_and_removed_from_python():
    try:
        g3ar.set_thread_limit(3)
        assert g3ar.thread_limit() == 3
        g3ar.set_thread_limit(1)
        assert g3ar.thread_limit() == 1
    finally:
        g3ar.set_thread_limit(0)
    assert g3ar.thread_limit() == 0


def test_the_package_declares_no_heavy_dependency_and_offers_the_extras():
    """`pip install .` pulls only numpy; torch, ray, pycolmap and matplotlib are extras."""
    import importlib.metadata
    import re

    by_extra = {}
    for requirement in importlib.metadata.requires("g3ar") or []:
        name = re.match(r"[A-Za-z0-9_.-]+", requirement).group(0)
        extra = re.search(r"extra\s*==\s*['\"]([^'\"]+)['\"]", requirement)
        by_extra.setdefault(extra.group(1) if extra else None, []).append(name)
    assert by_extra[None] == ["numpy"]
    for extra, package in (("report", "matplotlib"), ("torch", "torch"), ("ray", "ray"), ("colmap", "pycolmap"),
                           ("geo", "laspy"), ("geo", "pyproj"), ("test", "pytest")):
        assert package in by_extra.get(extra, []), (extra, by_extra)
