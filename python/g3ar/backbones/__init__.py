"""Neural backbones in Python and the conversions they share with the TorchScript export.

``conversions`` maps each family's raw outputs to the g3ar contract (docs/backbones.md). The
Python backbones (``VGGT``, ``Pi3``, ``DA3``) import the official packages lazily, so
``import g3ar`` works without them and a missing package is named when a backbone is built.
``ray_scheduler.run_chunks_on_ray`` spreads chunks over a Ray cluster with the policy of the C++
ChunkScheduler.
"""
import importlib

from . import conversions  # noqa: F401

__all__ = ["conversions", "require", "ContractBackbone", "VGGT", "Pi3", "DA3"]


def require(module: str, package: str):
    """Imports ``module`` or raises ImportError naming the package to install."""
    try:
        return importlib.import_module(module)
    except ImportError as error:
        raise ImportError(f"this backbone needs the '{package}' package ({module} is not importable: {error}); "
                          f"install it, e.g. pip install {package}") from error


from .contract_backbone import DA3, ContractBackbone, Pi3, VGGT  # noqa: E402
