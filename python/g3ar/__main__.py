"""``python -m g3ar``: the g3ar command, with the same subcommands and options as the native
executable (both run the library's command line), plus backbones written in Python::

    python -m g3ar run data/tiny --workspace ws --backbone python:g3ar.backbones.VGGT

``--executor ray [--ray-address ADDR]`` runs the graph stage's tasks and chunk inference on a Ray
cluster (g3ar.distributed.RayGraphExecutor, RayInferenceExecutor; docs/distributed.md).

``python:MODULE.NAME`` names a Backbone subclass or any callable returning a Backbone (the
factories ``g3ar.backbones.VGGT``, ``Pi3``, ``DA3``). With several workers and as many CUDA
devices, a callable taking ``device`` gets ``cuda:0``, ``cuda:1``, ... .
"""
import importlib
import inspect
import logging
import os
import sys

from . import _core

# Python backbones must outlive the C++ run that uses them.
_alive = []


def _device_count() -> int:
    try:
        import torch
    except ImportError:
        return 0
    return torch.cuda.device_count() if torch.cuda.is_available() else 0


def backbone_factory(spec: str):
    """The class or callable ``python:MODULE.NAME`` names (ValueError naming what is wrong)."""
    target = spec.split(":", 1)[1] if ":" in spec else ""
    module_name, _, name = target.rpartition(".")
    if not module_name or not name:
        raise ValueError(f"backbone '{spec}': expected python:MODULE.NAME, e.g. python:g3ar.backbones.VGGT")
    try:
        return getattr(importlib.import_module(module_name), name)
    except (ImportError, AttributeError) as error:
        raise ValueError(f"backbone '{spec}': {error}") from error


def make_backbones(spec: str, workers: int):
    """The backbones of ``python:MODULE.NAME``, one per worker."""
    factory = backbone_factory(spec)
    takes_device = "device" in inspect.signature(factory).parameters
    spread = takes_device and workers > 1 and _device_count() >= workers
    backbones = []
    for worker in range(workers):
        backbone = factory(device=f"cuda:{worker}") if spread else factory()
        if not isinstance(backbone, _core.Backbone):
            raise TypeError(f"backbone '{spec}' made a {type(backbone).__name__}, not a g3ar.Backbone")
        backbones.append(backbone)
    _alive.extend(backbones)
    return backbones


def _report(args):
    from .report import main as report_main

    return report_main(args)


def _graph_executor(name: str, workspace: str, address: str):
    from .distributed import make_graph_executor

    return make_graph_executor(name, workspace, address)


def _inference_executor(name: str, workspace: str, address: str, backbone):
    from .distributed import make_inference_executor

    return make_inference_executor(name, workspace, address, backbone)


def main(argv=None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    # The library's messages arrive through logging (logger "g3ar"): shown as the native command shows them.
    # Other libraries' loggers (matplotlib's font matching, ray) only from warnings on; the C++
    # side already filters g3ar's by -q / -v.
    logging.basicConfig(stream=sys.stderr, level=logging.WARNING, format="[g3ar %(levelname)s] %(message)s")
    logging.getLogger("g3ar").setLevel(logging.DEBUG)
    for level in (logging.DEBUG, logging.INFO, logging.WARNING, logging.ERROR):
        logging.addLevelName(level, logging.getLevelName(level).lower())
    # `g3ar` when run as the package's console script, else `python -m g3ar`.
    program = "g3ar" if os.path.basename(sys.argv[0]) == "g3ar" else "python -m g3ar"
    return _core.run_command_line(args, make_backbones, _report, program, _graph_executor, _inference_executor)


if __name__ == "__main__":
    sys.exit(main())
