// A z-buffered software rasteriser for synthetic scenes: RGB (supersampled, box-filtered, with
// band-limited textures) and exact depth along the optical axis.
#pragma once

#include <cstdint>
#include <filesystem>
#include <vector>

#include <Eigen/Core>

#include "g3ar/backbone/chunk_prediction.h"
#include "g3ar/core/camera.h"
#include "g3ar/core/rigid3.h"
#include "g3ar/synth/scene.h"

namespace g3ar {

struct RenderOptions {
  int supersampling = 2;     // samples per pixel along each axis for colour
  bool render_color = true;  // false: depth only
  double near = 0.5;         // metres
  void Check() const;
};

struct RenderedView {
  int width = 0, height = 0;
  std::vector<uint8_t> rgb;  // height x width x 3, row-major (empty without colour)
  FloatRaster depth;         // z along the optical axis; 0 where no surface is seen
  Eigen::Matrix<int32_t, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> triangle;  // -1: sky
};

// Renders `scene` through a pinhole `camera` (distortion ignored) at cam_from_world. Depth is
// exact at each pixel centre: the centre ray intersected with the visible triangle.
RenderedView RenderView(const Scene& scene, const Camera& camera, const Rigid3d& cam_from_world,
                        const RenderOptions& options = {});

// Writes the colour image (format from the extension, e.g. .jpg or .png); throws
// std::runtime_error when it cannot, std::invalid_argument for a view without colour.
void WriteImage(const RenderedView& view, const std::filesystem::path& path, int jpeg_quality = 92);

}  // namespace g3ar
