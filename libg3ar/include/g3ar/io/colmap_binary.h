// COLMAP binary models (cameras.bin, images.bin, points3D.bin; docs/formats.md, "COLMAP models"):
// little-endian, pose world-to-camera, quaternion qw qx qy qz, principal points in COLMAP's
// convention (first pixel centre at (0.5, 0.5)), ids 1-based (g3ar id + 1) as in the text model.
// Camera models as the text writer chooses them (ColmapCameraModel).
#pragma once

#include <filesystem>
#include <vector>

#include "g3ar/io/colmap_text.h"

namespace g3ar {

// Writes the three files into `folder` (created), cameras and tracks as WriteColmapTextModel.
void WriteColmapBinaryModel(const std::filesystem::path& folder, const std::vector<Camera>& cameras,
                            const std::vector<ColmapImage>& images, const std::vector<ColmapPoint3D>& points = {});

// Reads cameras.bin (PINHOLE, SIMPLE_PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV), images.bin with
// their 2-D points and points3D.bin with the tracks. Throws std::invalid_argument on a truncated
// file or an unsupported camera model, naming the file.
ColmapModel ReadColmapBinaryModel(const std::filesystem::path& folder);

}  // namespace g3ar
