// Bringing a chunk's images to a network's input size (docs/backbones.md): the resize rules of
// the published models, the layout each image gets (resize, then crop or pad), the mapping from
// model pixels back to original pixels that every prediction records, and the [S, 3, H, W]
// float batch itself. Torch-free, so the rules are tested without libtorch.
#pragma once

#include <string>
#include <vector>

#include "g3ar/backbone/chunk_prediction.h"
#include "g3ar/core/image_collection.h"

namespace g3ar {

enum class ResizeRule {
  kVggtCrop,          // width -> target, height scaled and rounded to x patch, centre-cropped to target
  kVggtPad,           // long side -> target, short side rounded to x patch, padded to target x target
  kPixelLimit,        // aspect kept, W * H <= pixel_limit, both sides x patch (Pi3)
  kUpperBoundResize,  // long side -> target, each side rounded to the nearest x patch (DA3)
};
const char* ResizeRuleName(ResizeRule rule);
ResizeRule ResizeRuleFromName(const std::string& name);  // vggt-crop | vggt-pad | pixel-limit | upper-bound-resize

struct ModelInputOptions {
  ResizeRule rule = ResizeRule::kVggtCrop;  // resize then crop or pad, as the model was trained
  int target_size = 518;     // pixels the rule aims at (VGGT: 518), a multiple of patch_size
  int patch_size = 14;       // pixels per ViT patch: the model sides are multiples of it
  int pixel_limit = 255000;  // kPixelLimit only
  float pad_value = 1.0f;    // padding colour in [0, 1] (VGGT pads with white)
  // Convention of the model's pixel coordinates (that of its intrinsics): VGGT's cx = W / 2 is
  // half-pixel centres; Pi3's recovered K with cx = (W - 1) / 2 is integer centres.
  PixelConvention convention = PixelConvention::kIntegerCenters;
  void Check() const;
};

// One image's way to the model size: resized to resized_width x resized_height, then the
// window starting at (left, top) of the resized image (negative: padding) of the model size.
struct ModelInputLayout {
  int original_width = 0, original_height = 0;
  int resized_width = 0, resized_height = 0;
  int left = 0, top = 0;
  int model_width = 0, model_height = 0;
  // Model pixels -> original pixels, both in `convention`.
  ModelToOriginal ToOriginal(PixelConvention convention) const;
};

// The layout of one image under the rule (padding to the rule's own size only).
ModelInputLayout PlanModelInput(int width, int height, const ModelInputOptions& options);

// Layouts of images of several sizes: each follows the rule, then all are padded (centred) to the
// largest model size among them, so one batch holds them (as VGGT's loader does).
std::vector<ModelInputLayout> PlanChunkInput(const std::vector<std::pair<int, int>>& sizes,
                                             const ModelInputOptions& options);

struct ModelInputBatch {
  int count = 0, height = 0, width = 0;
  std::vector<float> data;  // [count, 3, height, width], RGB in [0, 1]
  std::vector<ModelInputLayout> layouts;
};

// Reads, resizes (area when shrinking, bicubic when enlarging), crops / pads and packs the images.
// Throws std::runtime_error naming an image that is missing or cannot be decoded.
ModelInputBatch LoadModelInputs(const ImageCollection& images, const std::vector<image_t>& image_ids,
                                const ModelInputOptions& options);

}  // namespace g3ar
