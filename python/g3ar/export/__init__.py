"""Export a family's official model as a TorchScript file that follows the g3ar contract.

    import g3ar.export
    from vggt.models.vggt import VGGT
    model = VGGT.from_pretrained("facebook/VGGT-1B").eval()
    g3ar.export.export(g3ar.export.VGGTContract(model), "vggt.pt", views=24)

The file then runs from C++ (``--backbone torchscript:vggt.pt``, ``g3ar::TorchScriptBackbone``).
The wrapper feeds the model the contract's input (``[S, 3, H, W]`` in [0, 1]; for DA3 the ImageNet
normalisation is applied first, outside the network), converts the raw outputs with
``g3ar.backbones.conversions`` and carries the attributes the C++ side reads (resize rule, sizes,
confidence kind, pixel convention). Models TorchScript cannot compile are traced: a traced file
runs only at the traced number of views and size (``g3ar_traced_views``, 0 when scripted), so
export one per chunk size you run, or use the Python backbones (``g3ar.backbones``).
"""
import io
from typing import Dict, Optional

import torch

from g3ar._files import write_bytes
from g3ar.backbones import conversions

CONTRACT_VERSION = 1


class ContractModule(torch.nn.Module):
    """Base of the wrappers: the contract attributes plus the wrapped official model."""

    def __init__(self, model: torch.nn.Module, name: str, resize: str, target_size: int, confidence: str,
                 pixel_convention: str, scale: str = "relative", patch_size: int = 14, pixel_limit: int = 255000):
        super().__init__()
        self.model = model
        self.g3ar_contract = CONTRACT_VERSION
        self.g3ar_name = name
        self.g3ar_resize = resize
        self.g3ar_target_size = target_size
        self.g3ar_patch_size = patch_size
        self.g3ar_pixel_limit = pixel_limit
        self.g3ar_confidence = confidence
        self.g3ar_scale = scale
        self.g3ar_pixel_convention = pixel_convention
        self.g3ar_traced_views = 0

    def forward(self, images: torch.Tensor) -> Dict[str, torch.Tensor]:
        """The contract's outputs for images [S, 3, H, W] in [0, 1] (run from Python)."""
        return self.convert(self.raw(images), images.shape[2], images.shape[3])


class VGGTContract(ContractModule):
    """VGGT (``vggt.models.vggt.VGGT``): crop rule at 518, K with cx = W / 2 (half-pixel centres)."""

    def __init__(self, model: torch.nn.Module, resize: str = "vggt-crop"):
        super().__init__(model, "vggt", resize, 518, "exp-plus-one", "half_centers")

    def raw(self, images: torch.Tensor) -> Dict[str, torch.Tensor]:
        out = self.model(images)
        return {"pose_enc": out["pose_enc"][0], "depth": out["depth"][0], "depth_conf": out["depth_conf"][0]}

    def convert(self, raw: Dict[str, torch.Tensor], height: int, width: int) -> Dict[str, torch.Tensor]:
        return conversions.vggt_to_contract(raw["pose_enc"], raw["depth"], raw["depth_conf"], height, width)


class Pi3Contract(ContractModule):
    """Pi3 / Pi3X (``pi3.models.pi3.Pi3``): pixel-limit rule, K from local points (integer centres)."""

    def __init__(self, model: torch.nn.Module):
        super().__init__(model, "pi3", "pixel-limit", 518, "sigmoid", "integer_centers")

    def raw(self, images: torch.Tensor) -> Dict[str, torch.Tensor]:
        out = self.model(images.unsqueeze(0))
        return {"camera_poses": out["camera_poses"][0], "local_points": out["local_points"][0],
                "conf": out["conf"][0]}

    def convert(self, raw: Dict[str, torch.Tensor], height: int, width: int) -> Dict[str, torch.Tensor]:
        return conversions.pi3_to_contract(raw["camera_poses"], raw["local_points"], raw["conf"])


class DA3Contract(ContractModule):
    """Depth Anything 3 (``depth_anything_3.api.DepthAnything3(...).model``): upper-bound resize at
    504, ImageNet normalisation outside the network, reference view "first"."""

    def __init__(self, model: torch.nn.Module):
        super().__init__(model, "da3", "upper-bound-resize", 504, "exp-plus-one", "half_centers")

    def raw(self, images: torch.Tensor) -> Dict[str, torch.Tensor]:
        out = self.model(conversions.da3_normalize(images).unsqueeze(0), None, None, export_feat_layers=[],
                         ref_view_strategy="first")
        return {"extrinsics": out["extrinsics"][0], "intrinsics": out["intrinsics"][0], "depth": out["depth"][0],
                "depth_conf": out["depth_conf"][0]}

    def convert(self, raw: Dict[str, torch.Tensor], height: int, width: int) -> Dict[str, torch.Tensor]:
        return conversions.da3_to_contract(raw["extrinsics"], raw["intrinsics"], raw["depth"], raw["depth_conf"])


class _Exported(torch.nn.Module):
    """What is saved: the (scripted or traced) raw model, the scripted conversion, the attributes."""

    def __init__(self, wrapper: ContractModule, raw_model: torch.nn.Module, converter: torch.nn.Module):
        super().__init__()
        self.raw_model = raw_model
        self.converter = converter
        for key, value in vars(wrapper).items():
            if key.startswith("g3ar_"):
                setattr(self, key, value)

    def forward(self, images: torch.Tensor) -> Dict[str, torch.Tensor]:
        return self.converter(self.raw_model(images), images.shape[2], images.shape[3])


class _Raw(torch.nn.Module):
    def __init__(self, wrapper: ContractModule):
        super().__init__()
        self.wrapper = wrapper

    def forward(self, images: torch.Tensor) -> Dict[str, torch.Tensor]:
        return self.wrapper.raw(images)


class _Converter(torch.nn.Module):
    def __init__(self, kind: str):
        super().__init__()
        self.kind = kind

    def forward(self, raw: Dict[str, torch.Tensor], height: int, width: int) -> Dict[str, torch.Tensor]:
        if self.kind == "vggt":
            return conversions.vggt_to_contract(raw["pose_enc"], raw["depth"], raw["depth_conf"], height, width)
        if self.kind == "pi3":
            return conversions.pi3_to_contract(raw["camera_poses"], raw["local_points"], raw["conf"])
        return conversions.da3_to_contract(raw["extrinsics"], raw["intrinsics"], raw["depth"], raw["depth_conf"])


def export(wrapper: ContractModule, path, views: int = 8, height: Optional[int] = None, width: Optional[int] = None,
           method: str = "auto") -> torch.jit.ScriptModule:
    """Saves ``wrapper`` as TorchScript at ``path`` and returns the saved module.

    method: "script" (torch.jit.script of the raw model), "trace" (torch.jit.trace on a random
    chunk of ``views`` images of ``height`` x ``width``, default the rule's target size square
    rounded to the patch size), or "auto" (script, else trace). The conversion is always scripted,
    so it follows the input's size at run time.
    """
    if method not in ("auto", "script", "trace"):
        raise ValueError(f"method must be auto | script | trace, got {method!r}")
    wrapper = wrapper.eval()
    raw = _Raw(wrapper).eval()
    scripted_raw = None
    if method in ("auto", "script"):
        try:
            scripted_raw = torch.jit.script(raw)
        except Exception as error:  # noqa: BLE001 - TorchScript raises many kinds
            if method == "script":
                raise RuntimeError(f"torch.jit.script cannot compile the {wrapper.g3ar_name} model: {error}") from error
    if scripted_raw is None:
        h = height or wrapper.g3ar_target_size
        w = width or wrapper.g3ar_target_size
        example = torch.rand(views, 3, h, w)
        with torch.no_grad():
            scripted_raw = torch.jit.trace(raw, example, strict=False, check_trace=False)
        wrapper.g3ar_traced_views = views
    exported = torch.jit.script(_Exported(wrapper, scripted_raw, torch.jit.script(_Converter(wrapper.g3ar_name))))
    buffer = io.BytesIO()  # saved whole or not at all, as every file g3ar writes
    torch.jit.save(exported, buffer)
    write_bytes(path, buffer.getvalue())
    return exported
