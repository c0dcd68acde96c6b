#include "g3ar/backbone/model_input.h"

#include <algorithm>
#include <array>
#include <cmath>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "g3ar/core/enum_names.h"
#include "g3ar/core/error.h"

namespace g3ar {
namespace {

int RoundToMultiple(double value, int multiple) {
  return std::max(multiple, static_cast<int>(std::lround(value / multiple)) * multiple);
}

}  // namespace

const char* ResizeRuleName(ResizeRule rule) {
  switch (rule) {
    case ResizeRule::kVggtCrop: return "vggt-crop";
    case ResizeRule::kVggtPad: return "vggt-pad";
    case ResizeRule::kPixelLimit: return "pixel-limit";
    case ResizeRule::kUpperBoundResize: return "upper-bound-resize";
  }
  return "unknown";
}

ResizeRule ResizeRuleFromName(const std::string& name) {
  return EnumFromName(name,
                      std::array<ResizeRule, 4>{ResizeRule::kVggtCrop, ResizeRule::kVggtPad, ResizeRule::kPixelLimit,
                                                ResizeRule::kUpperBoundResize},
                      ResizeRuleName, "resize rule");
}

void ModelInputOptions::Check() const {
  G3AR_CHECK_ARG(target_size >= 1 && patch_size >= 1 && target_size % patch_size == 0,
                 "ModelInputOptions: target_size ({}) must be a positive multiple of patch_size ({})", target_size,
                 patch_size);
  G3AR_CHECK_ARG(pixel_limit >= patch_size * patch_size, "ModelInputOptions.pixel_limit must be >= patch_size^2");
  G3AR_CHECK_ARG(pad_value >= 0 && pad_value <= 1, "ModelInputOptions.pad_value must be in [0, 1]");
}

ModelToOriginal ModelInputLayout::ToOriginal(PixelConvention convention) const {
  // Resizing maps original x to resized (x + c) * s - c, with c = 0.5 for integer centres and 0
  // for half centres; the window then subtracts `left`.
  const double c = convention == PixelConvention::kIntegerCenters ? 0.5 : 0.0;
  const double sx = static_cast<double>(resized_width) / original_width;
  const double sy = static_cast<double>(resized_height) / original_height;
  ModelToOriginal m;
  m.scale_x = 1.0 / sx;
  m.scale_y = 1.0 / sy;
  m.offset_x = (left + c) / sx - c;
  m.offset_y = (top + c) / sy - c;
  m.original_width = original_width;
  m.original_height = original_height;
  return m;
}

ModelInputLayout PlanModelInput(int width, int height, const ModelInputOptions& options) {
  options.Check();
  G3AR_CHECK_ARG(width > 0 && height > 0, "image size {}x{} is not positive", width, height);
  const int target = options.target_size, patch = options.patch_size;
  ModelInputLayout layout;
  layout.original_width = width;
  layout.original_height = height;
  switch (options.rule) {
    case ResizeRule::kVggtCrop:
      layout.resized_width = target;
      layout.resized_height = RoundToMultiple(height * (static_cast<double>(target) / width), patch);
      layout.model_width = target;
      layout.model_height = std::min(layout.resized_height, target);
      break;
    case ResizeRule::kVggtPad:
      if (width >= height) {
        layout.resized_width = target;
        layout.resized_height = std::min(target, RoundToMultiple(height * (static_cast<double>(target) / width), patch));
      } else {
        layout.resized_height = target;
        layout.resized_width = std::min(target, RoundToMultiple(width * (static_cast<double>(target) / height), patch));
      }
      layout.model_width = layout.model_height = target;
      break;
    case ResizeRule::kPixelLimit: {
      const double scale = std::sqrt(static_cast<double>(options.pixel_limit) / (static_cast<double>(width) * height));
      const double w = width * scale, h = height * scale;
      int k = std::max(1, static_cast<int>(std::lround(w / patch)));
      int m = std::max(1, static_cast<int>(std::lround(h / patch)));
      while (static_cast<long long>(k) * patch * m * patch > options.pixel_limit) {
        if (static_cast<double>(k) / m > w / h && k > 1) {
          --k;
        } else if (m > 1) {
          --m;
        } else {
          --k;
        }
      }
      layout.resized_width = layout.model_width = k * patch;
      layout.resized_height = layout.model_height = m * patch;
      break;
    }
    case ResizeRule::kUpperBoundResize: {
      const double scale = static_cast<double>(target) / std::max(width, height);
      layout.resized_width = layout.model_width = RoundToMultiple(width * scale, patch);
      layout.resized_height = layout.model_height = RoundToMultiple(height * scale, patch);
      break;
    }
  }
  // Centred crop (positive) or padding (negative).
  layout.left = (layout.resized_width - layout.model_width) / 2;
  layout.top = (layout.resized_height - layout.model_height) / 2;
  if (layout.resized_width < layout.model_width) layout.left = -((layout.model_width - layout.resized_width) / 2);
  if (layout.resized_height < layout.model_height) layout.top = -((layout.model_height - layout.resized_height) / 2);
  return layout;
}

std::vector<ModelInputLayout> PlanChunkInput(const std::vector<std::pair<int, int>>& sizes,
                                             const ModelInputOptions& options) {
  std::vector<ModelInputLayout> layouts;
  int width = 0, height = 0;
  for (const auto& [w, h] : sizes) {
    layouts.push_back(PlanModelInput(w, h, options));
    width = std::max(width, layouts.back().model_width);
    height = std::max(height, layouts.back().model_height);
  }
  for (ModelInputLayout& layout : layouts) {
    layout.left -= (width - layout.model_width) / 2;
    layout.top -= (height - layout.model_height) / 2;
    layout.model_width = width;
    layout.model_height = height;
  }
  return layouts;
}

ModelInputBatch LoadModelInputs(const ImageCollection& images, const std::vector<image_t>& image_ids,
                                const ModelInputOptions& options) {
  options.Check();
  G3AR_CHECK_ARG(!image_ids.empty(), "LoadModelInputs: no images");
  std::vector<cv::Mat> rgb(image_ids.size());
  std::vector<std::pair<int, int>> sizes;
  for (size_t k = 0; k < image_ids.size(); ++k) {
    G3AR_CHECK_ARG(image_ids[k] < images.NumImages(), "LoadModelInputs: image id {} out of range", image_ids[k]);
    const std::filesystem::path path = images.ImagePath(image_ids[k]);
    cv::Mat bgr = cv::imread(path.string(), cv::IMREAD_COLOR);
    if (bgr.empty()) G3AR_THROW_RUNTIME("cannot read image {} (missing, or not a decodable image)", path.string());
    cv::cvtColor(bgr, rgb[k], cv::COLOR_BGR2RGB);
    sizes.emplace_back(rgb[k].cols, rgb[k].rows);
  }
  ModelInputBatch batch;
  batch.layouts = PlanChunkInput(sizes, options);
  batch.count = static_cast<int>(image_ids.size());
  batch.width = batch.layouts.front().model_width;
  batch.height = batch.layouts.front().model_height;
  const size_t plane = static_cast<size_t>(batch.width) * batch.height;
  batch.data.assign(plane * 3 * batch.count, options.pad_value);
  for (size_t k = 0; k < image_ids.size(); ++k) {
    const ModelInputLayout& layout = batch.layouts[k];
    cv::Mat resized;
    const bool shrink = layout.resized_width < layout.original_width;
    cv::resize(rgb[k], resized, cv::Size(layout.resized_width, layout.resized_height), 0, 0,
               shrink ? cv::INTER_AREA : cv::INTER_CUBIC);
    float* out = batch.data.data() + plane * 3 * k;
    for (int y = 0; y < batch.height; ++y) {
      const int ry = y + layout.top;
      if (ry < 0 || ry >= resized.rows) continue;
      const uint8_t* row = resized.ptr<uint8_t>(ry);
      for (int x = 0; x < batch.width; ++x) {
        const int rx = x + layout.left;
        if (rx < 0 || rx >= resized.cols) continue;
        for (int c = 0; c < 3; ++c) out[c * plane + static_cast<size_t>(y) * batch.width + x] = row[3 * rx + c] / 255.0f;
      }
    }
  }
  return batch;
}

}  // namespace g3ar
