#include "g3ar/torch/torchscript_backbone.h"

#include <ATen/Parallel.h>
#include <torch/script.h>

#include "torch_support.h"
#include "g3ar/backbone/backbone_registry.h"
#include "g3ar/core/error.h"
#include "g3ar/core/logging.h"
#include "g3ar/core/threading.h"

namespace g3ar {
namespace {

using internal::IntAttribute;
using internal::StringAttribute;

torch::Dtype DtypeFromName(const std::string& name) {
  if (name == "float32") return torch::kFloat32;
  if (name == "float16") return torch::kFloat16;
  if (name == "bfloat16") return torch::kBFloat16;
  G3AR_THROW_ARG("unknown dtype '{}' (float32 | float16 | bfloat16)", name);
}

ConfidenceKind ConfidenceFromContract(const std::string& name) {
  if (name == "exp-plus-one") return ConfidenceKind::kExpPlusOne;
  if (name == "sigmoid") return ConfidenceKind::kSigmoid;
  if (name == "other") return ConfidenceKind::kOther;
  G3AR_THROW_ARG("TorchScript module attribute 'g3ar_confidence' is '{}' (exp-plus-one | sigmoid | other)", name);
}

// The output tensor `key`, on the CPU as contiguous float32, with shape [S, dims...] where a
// trailing 1 may be dropped; throws naming the key.
torch::Tensor OutputTensor(const c10::impl::GenericDict& outputs, const std::string& key,
                           const std::vector<std::vector<int64_t>>& shapes, bool required, const std::string& model) {
  const auto it = outputs.find(key);
  if (it == outputs.end()) {
    if (!required) return {};
    G3AR_THROW_RUNTIME("backbone '{}': output has no '{}' (the g3ar contract needs cam_from_world, intrinsics, "
                       "depth, confidence)",
                       model, key);
  }
  if (!it->value().isTensor()) G3AR_THROW_RUNTIME("backbone '{}': output '{}' is not a tensor", model, key);
  torch::Tensor t = it->value().toTensor();
  if (!t.is_floating_point()) {
    G3AR_THROW_RUNTIME("backbone '{}': output '{}' has dtype {}, not floating point", model, key,
                       std::string(c10::toString(t.scalar_type())));
  }
  bool matched = false;
  for (const std::vector<int64_t>& shape : shapes) {
    if (t.sizes().vec() == shape) matched = true;
  }
  if (!matched) {
    std::string expected;
    for (const auto& shape : shapes) expected += (expected.empty() ? "" : " or ") + c10::str(c10::IntArrayRef(shape));
    G3AR_THROW_RUNTIME("backbone '{}': output '{}' has shape {}, expected {}", model, key, c10::str(t.sizes()),
                       expected);
  }
  t = t.to(torch::kCPU, torch::kFloat32).contiguous();
  if (!torch::isfinite(t).all().item<bool>()) {
    G3AR_THROW_RUNTIME("backbone '{}': output '{}' holds NaN or infinite values", model, key);
  }
  return t;
}

}  // namespace

void TorchScriptBackboneOptions::Check() const {
  G3AR_CHECK_ARG(!model_path.empty(), "TorchScriptBackboneOptions.model_path is empty");
  G3AR_CHECK_ARG(device == "cpu" || device.rfind("cuda", 0) == 0, "unknown device '{}' (cpu | cuda | cuda:N)", device);
  DtypeFromName(dtype);
}

struct TorchScriptBackbone::Impl {
  TorchScriptBackboneOptions options;
  TorchScriptModelInfo info;
  torch::jit::Module module;
  torch::Device device = torch::kCPU;
  torch::Dtype dtype = torch::kFloat32;
};

TorchScriptBackbone::TorchScriptBackbone(const TorchScriptBackboneOptions& options) : impl_(std::make_unique<Impl>()) {
  options.Check();
  impl_->options = options;
  impl_->dtype = DtypeFromName(options.dtype);
  impl_->module = internal::LoadContractModule(options.model_path, options.device, &impl_->device);
  const torch::jit::Module& m = impl_->module;
  TorchScriptModelInfo& info = impl_->info;
  info.contract = 1;
  info.name = StringAttribute(m, "g3ar_name", nullptr);
  info.input.rule = ResizeRuleFromName(StringAttribute(m, "g3ar_resize", nullptr));
  info.input.target_size = static_cast<int>(IntAttribute(m, "g3ar_target_size", std::nullopt));
  info.input.patch_size = static_cast<int>(IntAttribute(m, "g3ar_patch_size", std::nullopt));
  info.input.pixel_limit = static_cast<int>(IntAttribute(m, "g3ar_pixel_limit", 255000));
  info.input.convention = PixelConventionFromName(StringAttribute(m, "g3ar_pixel_convention", "integer_centers"));
  info.input.Check();
  info.confidence_kind = ConfidenceFromContract(StringAttribute(m, "g3ar_confidence", "other"));
  info.scale_kind = ScaleKindFromName(StringAttribute(m, "g3ar_scale", "relative"));
  try {
    impl_->module.to(impl_->device, impl_->dtype);
  } catch (const c10::Error& e) {
    G3AR_THROW_ARG("cannot move the model to {} / {}: {}", options.device, options.dtype,
                   e.what_without_backtrace());
  }
  impl_->module.eval();
  LogInfo("TorchScript backbone '{}' from {} on {} ({}), input rule {} {}", info.name, options.model_path.string(),
          options.device, options.dtype, ResizeRuleName(info.input.rule), info.input.target_size);
}

TorchScriptBackbone::~TorchScriptBackbone() = default;

std::string TorchScriptBackbone::Name() const { return impl_->info.name; }

const TorchScriptModelInfo& TorchScriptBackbone::info() const { return impl_->info; }

ChunkPrediction TorchScriptBackbone::Predict(const ImageCollection& images, const Chunk& chunk) {
  chunk.Check();
  const TorchScriptModelInfo& info = impl_->info;
  const ModelInputBatch batch = LoadModelInputs(images, chunk.members, info.input);
  const int64_t S = batch.count, H = batch.height, W = batch.width;
  c10::InferenceMode inference;  // no autograd state for anything below
  // `--threads N`: torch's intra-op pool (process-wide, all cores by default) within it too.
  if (ThreadLimit() > 0 && at::get_num_threads() != ThreadLimit()) at::set_num_threads(ThreadLimit());
  const torch::Tensor input =
      torch::from_blob(const_cast<float*>(batch.data.data()), {S, 3, H, W}, torch::kFloat32).to(impl_->device, impl_->dtype);
  c10::IValue result;
  try {
    result = impl_->module.forward({input});
  } catch (const std::exception& e) {
    G3AR_THROW_RUNTIME("backbone '{}' failed on chunk {} ({} images of {}x{}): {}", info.name, chunk.chunk_id, S, W, H,
                       e.what());
  }
  return internal::PredictionFromOutputs(result, info, chunk, batch);
}

namespace internal {

ChunkPrediction PredictionFromOutputs(const c10::IValue& result, const TorchScriptModelInfo& info, const Chunk& chunk,
                                      const ModelInputBatch& batch) {
  const int64_t S = batch.count, H = batch.height, W = batch.width;
  G3AR_CHECK_ARG(S == static_cast<int64_t>(chunk.members.size()) && S == static_cast<int64_t>(batch.layouts.size()),
                 "chunk {}: {} images, a batch of {} with {} layouts", chunk.chunk_id, chunk.members.size(), S,
                 batch.layouts.size());
  if (!result.isGenericDict()) {
    G3AR_THROW_RUNTIME("backbone '{}': forward must return Dict[str, Tensor], got {}", info.name, result.tagKind());
  }
  const c10::impl::GenericDict outputs = result.toGenericDict();
  const torch::Tensor cam = OutputTensor(outputs, "cam_from_world", {{S, 3, 4}, {S, 4, 4}}, true, info.name);
  const torch::Tensor K = OutputTensor(outputs, "intrinsics", {{S, 3, 3}}, true, info.name);
  const torch::Tensor depth = OutputTensor(outputs, "depth", {{S, H, W}, {S, H, W, 1}}, true, info.name);
  const torch::Tensor confidence = OutputTensor(outputs, "confidence", {{S, H, W}, {S, H, W, 1}}, true, info.name);
  const torch::Tensor points = OutputTensor(outputs, "points", {{S, H, W, 3}}, false, info.name);

  ChunkPrediction prediction;
  prediction.chunk_id = chunk.chunk_id;
  prediction.backbone = info.name;
  prediction.height = static_cast<int>(H);
  prediction.width = static_cast<int>(W);
  prediction.scale_kind = info.scale_kind;
  prediction.confidence_kind = info.confidence_kind;
  prediction.pixel_convention = info.input.convention;
  const auto cam_a = cam.accessor<float, 3>();
  const auto k_a = K.accessor<float, 3>();
  const size_t plane = static_cast<size_t>(H) * W;
  for (int64_t s = 0; s < S; ++s) {
    ImagePrediction image;
    image.image_id = chunk.members[s];
    Eigen::Matrix3d R;
    Eigen::Vector3d t;
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) R(r, c) = cam_a[s][r][c];
      t(r) = cam_a[s][r][3];
    }
    const Eigen::JacobiSVD<Eigen::Matrix3d> svd(R, Eigen::ComputeFullU | Eigen::ComputeFullV);
    const Eigen::Matrix3d orthonormal = svd.matrixU() * svd.matrixV().transpose();
    if ((orthonormal - R).norm() > 1e-3 || orthonormal.determinant() < 0) {
      G3AR_THROW_RUNTIME("backbone '{}': output 'cam_from_world' of image {} is not a rotation (|R - R*| = {:.3g})",
                         info.name, image.image_id, (orthonormal - R).norm());
    }
    image.cam_from_chunk = Rigid3d(Eigen::Quaterniond(orthonormal), t);
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) image.K(r, c) = k_a[s][r][c];
    }
    image.to_original = batch.layouts[s].ToOriginal(info.input.convention);
    image.depth = Eigen::Map<const FloatRaster>(depth.data_ptr<float>() + plane * s, H, W);
    image.confidence = Eigen::Map<const FloatRaster>(confidence.data_ptr<float>() + plane * s, H, W);
    image.confidence_normalized.resize(H, W);
    image.valid.resize(H, W);
    for (Eigen::Index k = 0; k < image.depth.size(); ++k) {
      image.confidence_normalized.data()[k] = NormalizedConfidence(info.confidence_kind, image.confidence.data()[k]);
      image.valid.data()[k] = image.depth.data()[k] > 0 ? 1 : 0;
    }
    if (points.defined()) {
      image.points = Eigen::Map<const PointRaster>(points.data_ptr<float>() + plane * 3 * s, H * W, 3);
    }
    prediction.images.push_back(std::move(image));
  }
  prediction.Check();
  return prediction;
}

}  // namespace internal

void RegisterTorchScriptBackbone() {
  RegisterBackbone("torchscript", [](const std::string& argument, const BackboneContext& context) {
    TorchScriptBackboneOptions options;
    options.model_path = argument;
    options.device = context.options.device;
    return std::unique_ptr<Backbone>(std::make_unique<TorchScriptBackbone>(options));
  });
}

}  // namespace g3ar
