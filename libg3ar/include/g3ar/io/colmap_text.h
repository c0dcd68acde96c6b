// COLMAP text models (cameras.txt, images.txt, points3D.txt): pose world-to-camera, quaternion
// written qw qx qy qz, principal points in COLMAP's pixel convention (first pixel centre at
// (0.5, 0.5)). Ids are written 1-based (g3ar id + 1), as COLMAP numbers them.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "g3ar/core/camera.h"
#include "g3ar/core/rigid3.h"
#include "g3ar/core/types.h"

namespace g3ar {

struct ColmapImage {
  image_t image_id = kInvalidImageId;
  camera_t camera_id = kInvalidCameraId;
  std::string name;
  Rigid3d cam_from_world;
};

// Writes the three files into `folder` (created); cameras use PINHOLE, or OPENCV when they have
// radial distortion. points3D.txt is written with its header and no points.
void WriteColmapTextModel(const std::filesystem::path& folder, const std::vector<Camera>& cameras,
                          const std::vector<ColmapImage>& images);

}  // namespace g3ar
