// COLMAP binary models (cameras.bin, images.bin, points3D.bin; docs/formats.md, "COLMAP models"):
// little-endian, pose world-to-camera, quaternion qw qx qy qz, principal points in COLMAP's
// convention (first pixel centre at (0.5, 0.5)), ids 1-based (g3ar id + 1) as in the text model.
// Camera models: PINHOLE (1) without distortion, OPENCV (4) with k1, k2 (p1 = p2 = 0).
#pragma once

#include <filesystem>
#include <vector>

#include "g3ar/io/colmap_text.h"

namespace g3ar {

// Writes the three files into `folder` (created); points3D.bin holds no points and the images no
// 2-D points.
void WriteColmapBinaryModel(const std::filesystem::path& folder, const std::vector<Camera>& cameras,
                            const std::vector<ColmapImage>& images);

// Reads cameras.bin and images.bin (PINHOLE, SIMPLE_PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV) and
// counts the points of points3D.bin. Throws std::invalid_argument on a truncated file or an
// unsupported camera model, naming the file.
ColmapModel ReadColmapBinaryModel(const std::filesystem::path& folder);

}  // namespace g3ar
