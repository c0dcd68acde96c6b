// A backbone from a TorchScript file that follows the g3ar contract (docs/backbones.md):
//   forward(images: Tensor[S, 3, H, W], float, RGB in [0, 1]) -> Dict[str, Tensor] with
//     cam_from_world [S, 3, 4] or [S, 4, 4]   world-to-camera, the model's frame = chunk frame
//     intrinsics     [S, 3, 3]                pixels of the model input
//     depth          [S, H, W] or [S, H, W, 1] z along the optical axis
//     confidence     [S, H, W] or [S, H, W, 1] raw, of the module's confidence kind
//     points         [S, H, W, 3]             optional, chunk frame
//   and module attributes: g3ar_contract (int, 1), g3ar_name (str), g3ar_resize (str: a
//   ResizeRule name), g3ar_target_size, g3ar_patch_size (int), optional g3ar_pixel_limit (int),
//   g3ar_confidence (str: exp-plus-one | sigmoid | other), g3ar_scale (relative | metric),
//   g3ar_pixel_convention (integer_centers | half_centers).
// The preprocessing (resize / crop / pad) is done here in C++ from those attributes and recorded
// in every image's model-to-original mapping. Built only with G3AR_WITH_TORCH (target
// g3ar::g3ar_torch); this header needs no torch headers.
#pragma once

#include <filesystem>
#include <memory>
#include <string>

#include "g3ar/backbone/backbone.h"
#include "g3ar/backbone/model_input.h"

namespace g3ar {

struct TorchScriptBackboneOptions {
  std::filesystem::path model_path;
  std::string device = "cpu";     // cpu | cuda | cuda:N
  std::string dtype = "float32";  // float32 | float16 | bfloat16 (input and model weights)
  void Check() const;
};

// What the module declares about itself.
struct TorchScriptModelInfo {
  int contract = 0;
  std::string name;
  ModelInputOptions input;
  ConfidenceKind confidence_kind = ConfidenceKind::kOther;
  ScaleKind scale_kind = ScaleKind::kRelative;
};

class TorchScriptBackbone : public Backbone {
 public:
  // Throws std::runtime_error when the file cannot be loaded, and std::invalid_argument naming
  // the attribute when the module does not declare the contract.
  explicit TorchScriptBackbone(const TorchScriptBackboneOptions& options);
  ~TorchScriptBackbone() override;
  TorchScriptBackbone(const TorchScriptBackbone&) = delete;
  TorchScriptBackbone& operator=(const TorchScriptBackbone&) = delete;

  std::string Name() const override;
  // Throws std::runtime_error naming the output key when the module's output breaks the contract
  // (missing key, wrong shape or dtype, non-finite values).
  ChunkPrediction Predict(const ImageCollection& images, const Chunk& chunk) override;

  const TorchScriptModelInfo& info() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Makes `torchscript:FILE` a backbone spec of the pipeline (pipeline/pipeline.h), on the device
// PipelineOptions::backbone.device names.
void RegisterTorchScriptBackbone();

}  // namespace g3ar
