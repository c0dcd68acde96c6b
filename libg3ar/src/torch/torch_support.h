// What the TorchScript plug-ins share (backbone, matcher, global descriptor): loading a module
// onto a device, reading its g3ar_* attributes, and images as [1, C, H, W] tensors.
#pragma once

#include <filesystem>
#include <optional>
#include <string>

#include <torch/script.h>

#include "g3ar/backbone/chunk_prediction.h"
#include "g3ar/backbone/model_input.h"
#include "g3ar/chunking/chunk.h"
#include "g3ar/torch/torchscript_backbone.h"

namespace g3ar::internal {

// The backbone contract's check of what forward returned for the images of `chunk` packed in
// `batch` (docs/backbones.md): a Dict[str, Tensor] with cam_from_world, intrinsics, depth and
// confidence (points optional) of the contract's shapes, floating point, finite, rotations that
// are rotations; the prediction it makes passes ChunkPrediction::Check. Throws
// std::runtime_error naming the key (or image) that breaks it. Fuzzed by tests/fuzz.
ChunkPrediction PredictionFromOutputs(const c10::IValue& result, const TorchScriptModelInfo& info, const Chunk& chunk,
                                      const ModelInputBatch& batch);

// The module at `path` on `device` (cpu | cuda | cuda:N), in eval mode, with its g3ar_contract
// checked (1). Throws std::runtime_error (file) or std::invalid_argument (device, contract).
torch::jit::Module LoadContractModule(const std::filesystem::path& path, const std::string& device,
                                      torch::Device* resolved_device);

// Attributes; without `fallback`, a missing one is an error naming it.
std::string StringAttribute(const torch::jit::Module& module, const char* name, const char* fallback);
int64_t IntAttribute(const torch::jit::Module& module, const char* name, std::optional<int64_t> fallback);
double DoubleAttribute(const torch::jit::Module& module, const char* name, std::optional<double> fallback);

// The image at `path` (grey when channels == 1, RGB when 3) with its longer side at most
// max_side (area resampling), as [1, C, H, W] float in [0, 1]; scale = resized / original size.
struct ImageTensor {
  torch::Tensor tensor;
  int original_width = 0, original_height = 0;
  double scale_x = 1, scale_y = 1;
};
ImageTensor LoadImageTensor(const std::filesystem::path& path, int max_side, int channels);

}  // namespace g3ar::internal
