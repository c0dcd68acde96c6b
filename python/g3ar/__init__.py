"""g3ar: graph-guided neural visual geometry for scalable multi-flight aerial registration.

The C++ library through pybind11: geometry (Rigid3d, Sim3d, Camera), the image collection, the
proximity graph, chunks, chunk predictions, the merge stage (Sim3Solver, ChunkGraph,
ChunkAssembler) and the evaluation metrics. Arrays are numpy, options are keyword-constructible:

    import g3ar
    scene = g3ar.make_synthetic_chunks(g3ar.SyntheticChunksOptions(seed=1))
    graph = g3ar.ChunkGraph(scene.chunks, scene.graph)
    forest = g3ar.build_alignment_forest(graph, "mst")
    result = g3ar.ChunkAssembler().assemble(scene.chunks, graph, forest, scene.predictions)
    print(g3ar.evaluate_poses(result.reconstruction, scene.ground_truth))

Models go to and from pycolmap with `pipeline.to_pycolmap()` / `g3ar.from_pycolmap(model)`, and
`pipeline.image("IMG_0447.jpg")` finds a registered image by name (g3ar.interop).

C++ log messages go to Python's logging module, logger "g3ar".
"""

from . import _core
from ._core import *  # noqa: F401,F403

_core._route_logs_to_python()

from . import synth  # noqa: E402  (g3ar.synth.make_scene, simulated_backbone)
from . import interop  # noqa: E402  (pycolmap in and out, images by name)
from .interop import from_pycolmap, to_pycolmap  # noqa: E402

interop._install()

from . import matchers  # noqa: E402  (learned matchers: registered by name, built on first use)

matchers.register()

__version__ = _core.__version__  # CMakeLists.txt's project() version, as the package metadata's

__all__ = [name for name in dir(_core) if not name.startswith("_")] + ["from_pycolmap", "to_pycolmap"]
