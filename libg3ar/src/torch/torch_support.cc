#include "torch_support.h"

#include <dlfcn.h>

#include <mutex>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "g3ar/core/error.h"
#include "g3ar/core/logging.h"

namespace g3ar::internal {
namespace {

// A CUDA build of the torch wheel keeps its CUDA half in libtorch_cuda.so, which g3ar does not
// link (so that building needs no CUDA toolkit); it is loaded when a CUDA device is asked for,
// from the directory the build found torch in (or $G3AR_TORCH_LIB_DIR).
void LoadTorchCuda() {
  static std::once_flag once;
  std::call_once(once, [] {
    if (dlopen("libtorch_cuda.so", RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD) != nullptr) return;  // loaded already
    const char* env = std::getenv("G3AR_TORCH_LIB_DIR");
    const std::string dir = env != nullptr ? env : G3AR_TORCH_LIB_DIR;
    if (dlopen((dir + "/libtorch_cuda.so").c_str(), RTLD_NOW | RTLD_GLOBAL) == nullptr) {
      LogWarning("cannot load {}/libtorch_cuda.so ({}): CUDA devices are unavailable", dir, dlerror());
    }
  });
}

}  // namespace

torch::jit::Module LoadContractModule(const std::filesystem::path& path, const std::string& device,
                                      torch::Device* resolved_device) {
  G3AR_CHECK_ARG(device == "cpu" || device.rfind("cuda", 0) == 0, "unknown device '{}' (cpu | cuda | cuda:N)", device);
  if (!std::filesystem::is_regular_file(path)) {
    G3AR_THROW_RUNTIME("cannot load TorchScript model {}: no such file", path.string());
  }
  if (device != "cpu") LoadTorchCuda();
  torch::Device target = torch::kCPU;
  try {
    target = torch::Device(device);
  } catch (const c10::Error& e) {
    G3AR_THROW_ARG("bad device '{}': {}", device, e.what_without_backtrace());
  }
  torch::jit::Module module;
  try {
    module = torch::jit::load(path.string(), torch::kCPU);
  } catch (const c10::Error& e) {
    G3AR_THROW_RUNTIME("cannot load TorchScript model {}: {}", path.string(), e.what_without_backtrace());
  }
  const int64_t contract = IntAttribute(module, "g3ar_contract", std::nullopt);
  G3AR_CHECK_ARG(contract == 1, "TorchScript module declares g3ar_contract {}; this g3ar reads contract 1", contract);
  if (resolved_device != nullptr) *resolved_device = target;
  return module;
}

std::string StringAttribute(const torch::jit::Module& module, const char* name, const char* fallback) {
  if (!module.hasattr(name)) {
    G3AR_CHECK_ARG(fallback != nullptr, "TorchScript module lacks the g3ar contract attribute '{}'", name);
    return fallback;
  }
  const c10::IValue value = module.attr(name);
  G3AR_CHECK_ARG(value.isString(), "TorchScript module attribute '{}' must be a str", name);
  return value.toStringRef();
}

int64_t IntAttribute(const torch::jit::Module& module, const char* name, std::optional<int64_t> fallback) {
  if (!module.hasattr(name)) {
    G3AR_CHECK_ARG(fallback.has_value(), "TorchScript module lacks the g3ar contract attribute '{}'", name);
    return *fallback;
  }
  const c10::IValue value = module.attr(name);
  G3AR_CHECK_ARG(value.isInt(), "TorchScript module attribute '{}' must be an int", name);
  return value.toInt();
}

double DoubleAttribute(const torch::jit::Module& module, const char* name, std::optional<double> fallback) {
  if (!module.hasattr(name)) {
    G3AR_CHECK_ARG(fallback.has_value(), "TorchScript module lacks the g3ar contract attribute '{}'", name);
    return *fallback;
  }
  const c10::IValue value = module.attr(name);
  G3AR_CHECK_ARG(value.isDouble() || value.isInt(), "TorchScript module attribute '{}' must be a number", name);
  return value.isDouble() ? value.toDouble() : static_cast<double>(value.toInt());
}

ImageTensor LoadImageTensor(const std::filesystem::path& path, int max_side, int channels) {
  G3AR_CHECK_ARG(channels == 1 || channels == 3, "image channels must be 1 or 3, got {}", channels);
  G3AR_CHECK_ARG(max_side >= 8, "the model's image size must be >= 8, got {}", max_side);
  cv::Mat image = cv::imread(path.string(), channels == 1 ? cv::IMREAD_GRAYSCALE : cv::IMREAD_COLOR);
  if (image.empty()) G3AR_THROW_RUNTIME("cannot read image {} (missing, or not a decodable image)", path.string());
  if (channels == 3) cv::cvtColor(image, image, cv::COLOR_BGR2RGB);
  ImageTensor out;
  out.original_width = image.cols;
  out.original_height = image.rows;
  const double scale = std::min(1.0, static_cast<double>(max_side) / std::max(image.cols, image.rows));
  if (scale < 1.0) {
    cv::resize(image, image, cv::Size(std::max(1, static_cast<int>(std::lround(image.cols * scale))),
                                      std::max(1, static_cast<int>(std::lround(image.rows * scale)))),
               0, 0, cv::INTER_AREA);
  }
  out.scale_x = static_cast<double>(image.cols) / out.original_width;
  out.scale_y = static_cast<double>(image.rows) / out.original_height;
  cv::Mat floats;
  image.convertTo(floats, CV_32F, 1.0 / 255.0);
  out.tensor = torch::from_blob(floats.data, {1, floats.rows, floats.cols, channels}, torch::kFloat32)
                   .permute({0, 3, 1, 2})
                   .clone(at::MemoryFormat::Contiguous);  // a copy: the cv::Mat goes away
  return out;
}

}  // namespace g3ar::internal
