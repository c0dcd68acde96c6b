#include "g3ar/torch/torchscript_matcher.h"

#include <fmt/format.h>

#include "torch_support.h"
#include "g3ar/core/error.h"

namespace g3ar {
namespace {

torch::Tensor RequireTensor(const c10::IValue& value, const std::string& what, const std::string& model) {
  if (!value.isTensor()) G3AR_THROW_RUNTIME("matcher '{}': {} is not a tensor", model, what);
  return value.toTensor();
}

}  // namespace

struct TorchScriptMatcher::Impl {
  mutable torch::jit::Module module;
  torch::Device device = torch::kCPU;
  std::string name, key;
  int max_image_size = 1024, channels = 1;
  double min_weight = kPaperMinWeight;
};

TorchScriptMatcher::TorchScriptMatcher(const std::filesystem::path& model_path, const std::string& device)
    : impl_(std::make_unique<Impl>()) {
  impl_->module = internal::LoadContractModule(model_path, device, &impl_->device);
  impl_->name = internal::StringAttribute(impl_->module, "g3ar_name", nullptr);
  impl_->max_image_size = static_cast<int>(internal::IntAttribute(impl_->module, "g3ar_max_image_size", std::nullopt));
  impl_->channels = static_cast<int>(internal::IntAttribute(impl_->module, "g3ar_channels", 1));
  impl_->min_weight = internal::DoubleAttribute(impl_->module, "g3ar_min_weight", kPaperMinWeight);
  for (const char* method : {"extract", "match"}) {
    G3AR_CHECK_ARG(impl_->module.find_method(method).has_value(), "TorchScript matcher {} has no method '{}'",
                   model_path.string(), method);
  }
  // Stored features are keyed by the model file (size and time) and its input settings.
  const auto size = std::filesystem::file_size(model_path);
  const auto time = std::filesystem::last_write_time(model_path).time_since_epoch().count();
  impl_->key = fmt::format("ts-{}-{}px-c{}-{:x}-{:x}", impl_->name, impl_->max_image_size, impl_->channels, size,
                           static_cast<uint64_t>(time));
  impl_->module.to(impl_->device);
  impl_->module.eval();
}

TorchScriptMatcher::~TorchScriptMatcher() = default;

std::string TorchScriptMatcher::Key() const { return impl_->key; }

double TorchScriptMatcher::CalibratedMinWeight() const { return impl_->min_weight; }

ImageFeatures TorchScriptMatcher::Extract(const std::filesystem::path& image_path) const {
  const internal::ImageTensor image = internal::LoadImageTensor(image_path, impl_->max_image_size, impl_->channels);
  c10::InferenceMode inference;
  c10::IValue out;
  try {
    out = impl_->module.get_method("extract")({image.tensor.to(impl_->device)});
  } catch (const std::exception& e) {
    G3AR_THROW_RUNTIME("matcher '{}' failed to extract {}: {}", impl_->name, image_path.string(), e.what());
  }
  if (!out.isGenericDict()) G3AR_THROW_RUNTIME("matcher '{}': extract must return Dict[str, Tensor]", impl_->name);
  const c10::impl::GenericDict dict = out.toGenericDict();
  for (const char* key : {"keypoints", "descriptors"}) {
    if (dict.find(key) == dict.end()) G3AR_THROW_RUNTIME("matcher '{}': extract output has no '{}'", impl_->name, key);
  }
  const torch::Tensor keypoints =
      RequireTensor(dict.at("keypoints"), "extract output 'keypoints'", impl_->name).to(torch::kCPU, torch::kFloat32).contiguous();
  const torch::Tensor descriptors =
      RequireTensor(dict.at("descriptors"), "extract output 'descriptors'", impl_->name).to(torch::kCPU, torch::kFloat32).contiguous();
  if (keypoints.dim() != 2 || keypoints.size(1) != 2) {
    G3AR_THROW_RUNTIME("matcher '{}': extract output 'keypoints' has shape {}, expected [N, 2]", impl_->name,
                       c10::str(keypoints.sizes()));
  }
  if (descriptors.dim() != 2 || descriptors.size(0) != keypoints.size(0)) {
    G3AR_THROW_RUNTIME("matcher '{}': extract output 'descriptors' has shape {}, expected [{}, D]", impl_->name,
                       c10::str(descriptors.sizes()), keypoints.size(0));
  }
  if (!torch::isfinite(keypoints).all().item<bool>() || !torch::isfinite(descriptors).all().item<bool>()) {
    G3AR_THROW_RUNTIME("matcher '{}': extract output holds NaN or infinite values", impl_->name);
  }
  ImageFeatures features;
  features.width = image.original_width;
  features.height = image.original_height;
  const Eigen::Index n = keypoints.size(0), d = descriptors.size(1);
  features.keypoints.resize(n, 2);
  features.scales = Eigen::VectorXf::Ones(n);
  features.descriptors = Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
      descriptors.data_ptr<float>(), n, d);
  const float* k = keypoints.data_ptr<float>();
  for (Eigen::Index i = 0; i < n; ++i) {
    // Integer pixel centres: x = (x' + 0.5) / s - 0.5.
    features.keypoints(i, 0) = static_cast<float>((k[2 * i] + 0.5) / image.scale_x - 0.5);
    features.keypoints(i, 1) = static_cast<float>((k[2 * i + 1] + 0.5) / image.scale_y - 0.5);
    const float norm = features.descriptors.row(i).norm();
    if (norm > 0) features.descriptors.row(i) /= norm;
  }
  return features;
}

std::vector<FeatureMatch> TorchScriptMatcher::Match(const ImageFeatures& first, const ImageFeatures& second) const {
  if (first.size() == 0 || second.size() == 0) return {};
  const auto keypoints = [&](const ImageFeatures& f) {
    return torch::from_blob(const_cast<float*>(f.keypoints.data()), {static_cast<int64_t>(f.size()), 2}, torch::kFloat32)
        .to(impl_->device);
  };
  const auto descriptors = [&](const ImageFeatures& f) {
    return torch::from_blob(const_cast<float*>(f.descriptors.data()),
                            {static_cast<int64_t>(f.size()), static_cast<int64_t>(f.descriptors.cols())}, torch::kFloat32)
        .to(impl_->device);
  };
  const auto size = [&](const ImageFeatures& f) {
    return torch::tensor({static_cast<float>(f.width), static_cast<float>(f.height)}).to(impl_->device);
  };
  c10::InferenceMode inference;
  c10::IValue out;
  try {
    out = impl_->module.get_method("match")(
        {keypoints(first), descriptors(first), keypoints(second), descriptors(second), size(first), size(second)});
  } catch (const std::exception& e) {
    G3AR_THROW_RUNTIME("matcher '{}' failed to match: {}", impl_->name, e.what());
  }
  const torch::Tensor pairs = RequireTensor(out, "match output", impl_->name).to(torch::kCPU, torch::kInt64).contiguous();
  if (pairs.dim() != 2 || pairs.size(1) != 2) {
    G3AR_THROW_RUNTIME("matcher '{}': match output has shape {}, expected [M, 2]", impl_->name, c10::str(pairs.sizes()));
  }
  std::vector<FeatureMatch> matches;
  const int64_t* p = pairs.data_ptr<int64_t>();
  for (int64_t m = 0; m < pairs.size(0); ++m) {
    const int64_t i = p[2 * m], j = p[2 * m + 1];
    if (i < 0 || j < 0 || i >= static_cast<int64_t>(first.size()) || j >= static_cast<int64_t>(second.size())) {
      G3AR_THROW_RUNTIME("matcher '{}': match ({}, {}) outside the keypoints ({}, {})", impl_->name, i, j, first.size(),
                         second.size());
    }
    matches.push_back({static_cast<uint32_t>(i), static_cast<uint32_t>(j),
                       (first.descriptors.row(i) - second.descriptors.row(j)).norm()});
  }
  return matches;
}

}  // namespace g3ar
