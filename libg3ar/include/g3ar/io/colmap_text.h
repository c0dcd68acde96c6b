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
  image_t image_id = kInvalidImageId;  // g3ar id (0-based; files hold id + 1)
  camera_t camera_id = kInvalidCameraId;  // g3ar id (0-based; files hold id + 1)
  std::string name;        // path relative to the images folder
  Rigid3d cam_from_world;  // the image's pose
};

// Writes the three files into `folder` (created); cameras use PINHOLE, or OPENCV when they have
// radial distortion. points3D.txt is written with its header and no points.
void WriteColmapTextModel(const std::filesystem::path& folder, const std::vector<Camera>& cameras,
                          const std::vector<ColmapImage>& images);

struct ColmapModel {
  std::vector<Camera> cameras;  // g3ar ids (COLMAP id - 1), integer-centre convention
  std::vector<ColmapImage> images;
  size_t num_points = 0;
};

// Reads cameras.txt and images.txt of `folder` (SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL,
// OPENCV cameras); points3D.txt is optional and only counted. Throws naming the file and line
// of anything it cannot read.
ColmapModel ReadColmapTextModel(const std::filesystem::path& folder);

// The parameter count of a COLMAP camera model id this reader knows (0-4); throws otherwise.
int ColmapModelNumParams(int model, const std::string& source);
// A camera from a COLMAP model id, size and parameters (1-based id), converted to g3ar's ids and
// integer-centre convention.
Camera CameraFromColmap(uint32_t colmap_id, int model, int width, int height, const std::vector<double>& params);

}  // namespace g3ar
