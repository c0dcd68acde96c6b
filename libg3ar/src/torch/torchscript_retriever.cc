#include "g3ar/torch/torchscript_retriever.h"

#include "torch_support.h"
#include "g3ar/core/error.h"
#include "g3ar/core/progress.h"

namespace g3ar {

struct TorchScriptRetriever::Impl {
  mutable torch::jit::Module module;
  torch::Device device = torch::kCPU;
  std::string name;
  int image_size = 512;
  bool standardize_per_flight = true;
};

TorchScriptRetriever::TorchScriptRetriever(const std::filesystem::path& model_path, const std::string& device,
                                           bool standardize_per_flight)
    : impl_(std::make_unique<Impl>()) {
  impl_->module = internal::LoadContractModule(model_path, device, &impl_->device);
  impl_->name = internal::StringAttribute(impl_->module, "g3ar_name", nullptr);
  impl_->image_size = static_cast<int>(internal::IntAttribute(impl_->module, "g3ar_image_size", std::nullopt));
  impl_->standardize_per_flight = standardize_per_flight;
  impl_->module.to(impl_->device);
  impl_->module.eval();
}

TorchScriptRetriever::~TorchScriptRetriever() = default;

std::vector<std::vector<ScoredImage>> TorchScriptRetriever::Retrieve(const ImageCollection& images, int top_k,
                                                                     int exclude_temporal_window) const {
  const size_t n = images.NumImages();
  std::vector<Eigen::VectorXd> descriptors(n);
  ProgressReporter progress("global descriptors", n);
  c10::InferenceMode inference;
  for (image_t i = 0; i < n; ++i) {
    const internal::ImageTensor image = internal::LoadImageTensor(images.ImagePath(i), impl_->image_size, 3);
    c10::IValue out;
    try {
      out = impl_->module.forward({image.tensor.to(impl_->device)});
    } catch (const std::exception& e) {
      G3AR_THROW_RUNTIME("descriptor '{}' failed on {}: {}", impl_->name, images.Image(i).name, e.what());
    }
    if (!out.isTensor()) G3AR_THROW_RUNTIME("descriptor '{}': forward must return a tensor", impl_->name);
    torch::Tensor d = out.toTensor().to(torch::kCPU, torch::kFloat64).contiguous();
    if (d.dim() == 2 && d.size(0) == 1) d = d[0].contiguous();
    if (d.dim() != 1 || d.size(0) < 1) {
      G3AR_THROW_RUNTIME("descriptor '{}': output has shape {}, expected [D] or [1, D]", impl_->name, c10::str(d.sizes()));
    }
    if (i > 0 && d.size(0) != descriptors[0].size()) {
      G3AR_THROW_RUNTIME("descriptor '{}': {} gives {} values, the first image {}", impl_->name, images.Image(i).name,
                         d.size(0), descriptors[0].size());
    }
    descriptors[i] = Eigen::Map<const Eigen::VectorXd>(d.data_ptr<double>(), d.size(0));
    if (!descriptors[i].allFinite()) G3AR_THROW_RUNTIME("descriptor '{}': NaN for {}", impl_->name, images.Image(i).name);
    const double norm = descriptors[i].norm();
    if (norm > 0) descriptors[i] /= norm;
    progress.Advance();
  }
  progress.Finish();
  Eigen::MatrixXf columns(descriptors.empty() ? 0 : descriptors[0].size(), static_cast<Eigen::Index>(n));
  for (size_t i = 0; i < n; ++i) columns.col(static_cast<Eigen::Index>(i)) = descriptors[i].cast<float>();
  return TopKByCosine(images, columns, top_k, exclude_temporal_window, impl_->standardize_per_flight);
}

}  // namespace g3ar
