"""Python backbones: a contract module (``g3ar.export`` wrapper around an official model, or any
module following the contract) run in this process, behind the C++ Backbone interface."""
import numpy as np

from .. import _core
from . import require

_CONFIDENCE_KINDS = {"exp-plus-one": "exp_plus_one", "sigmoid": "sigmoid", "other": "other"}


class ContractBackbone(_core.Backbone):
    """Runs ``module`` (attributes ``g3ar_*`` and ``forward(images) -> dict`` as in
    docs/backbones.md) on ``device`` with ``dtype``; the C++ side sees an ordinary Backbone, so the
    scheduler can drive one per device."""

    def __init__(self, module, device: str = "cpu", dtype: str = "float32"):
        super().__init__()
        self._torch = require("torch", "torch")
        self.device = self._torch.device(device)
        self.dtype = {"float32": self._torch.float32, "float16": self._torch.float16,
                      "bfloat16": self._torch.bfloat16}[dtype]
        self.module = module.eval().to(self.device)
        self.input = _core.ModelInputOptions()
        self.input.rule = module.g3ar_resize
        self.input.target_size = int(module.g3ar_target_size)
        self.input.patch_size = int(module.g3ar_patch_size)
        self.input.pixel_limit = int(getattr(module, "g3ar_pixel_limit", 255000))
        self.input.convention = _core.PixelConvention(module.g3ar_pixel_convention)
        self.confidence = module.g3ar_confidence

    def name(self) -> str:
        return str(self.module.g3ar_name)

    def predict(self, images, chunk):
        torch = self._torch
        batch, layouts = _core.load_model_inputs(images, list(chunk.members), self.input)
        limit = _core.thread_limit()  # `--threads N` / PipelineOptions.num_threads: torch's pool too
        if limit > 0 and torch.get_num_threads() != limit:
            torch.set_num_threads(limit)
        with torch.inference_mode():
            autocast = self.dtype != torch.float32
            with torch.autocast(self.device.type, dtype=self.dtype, enabled=autocast):
                out = self.module(torch.from_numpy(batch).to(self.device))
        out = {key: value.float().cpu().numpy() for key, value in out.items()}
        s, h, w = batch.shape[0], batch.shape[2], batch.shape[3]
        prediction = _core.ChunkPrediction()
        prediction.chunk_id = chunk.chunk_id
        prediction.backbone = self.name()
        prediction.height, prediction.width = h, w
        prediction.confidence_kind = _core.ConfidenceKind(_CONFIDENCE_KINDS[self.confidence])
        prediction.scale_kind = _core.ScaleKind(str(getattr(self.module, "g3ar_scale", "relative")))
        prediction.pixel_convention = self.input.convention
        depth = out["depth"].reshape(s, h, w)
        confidence = out["confidence"].reshape(s, h, w)
        for k, image_id in enumerate(chunk.members):
            image = _core.ImagePrediction()
            image.image_id = image_id
            image.cam_from_chunk = _core.Rigid3d.from_matrix(out["cam_from_world"][k][:3].astype(np.float64))
            image.K = out["intrinsics"][k].astype(np.float64)
            image.to_original = layouts[k].to_original(self.input.convention)
            image.depth = depth[k]
            image.confidence = confidence[k]
            image.confidence_normalized = _core.normalized_confidence(prediction.confidence_kind, confidence[k])
            image.valid = (depth[k] > 0).astype(np.uint8)
            if "points" in out:
                image.points = out["points"][k].reshape(h * w, 3)
            prediction.images.append(image)
        prediction.check()
        return prediction


def VGGT(weights: str = "facebook/VGGT-1B", device: str = "cpu", dtype: str = "float32", model=None):
    """VGGT from the official ``vggt`` package (``model`` skips loading, e.g. for a stand-in)."""
    from ..export import VGGTContract
    if model is None:
        model = require("vggt.models.vggt", "vggt").VGGT.from_pretrained(weights)
    return ContractBackbone(VGGTContract(model), device, dtype)


def Pi3(weights: str = "yyfz233/Pi3", device: str = "cpu", dtype: str = "float32", model=None):
    """Pi3 from the official ``pi3`` package."""
    from ..export import Pi3Contract
    if model is None:
        model = require("pi3.models.pi3", "pi3").Pi3.from_pretrained(weights)
    return ContractBackbone(Pi3Contract(model), device, dtype)


def DA3(model_name: str = "da3-small", weights: str = None, device: str = "cpu", dtype: str = "float32", model=None):
    """Depth Anything 3 from the ``depth-anything-3`` package: ``weights`` (a hub name) loads a
    checkpoint; without, ``model_name`` builds the architecture with random weights (to time it or
    test the route)."""
    from ..export import DA3Contract
    if model is None:
        api = require("depth_anything_3.api", "depth-anything-3")
        net = api.DepthAnything3.from_pretrained(weights) if weights else api.DepthAnything3(model_name=model_name)
        model = net.model
    return ContractBackbone(DA3Contract(model), device, dtype)
