// COLMAP text models (cameras.txt, images.txt, points3D.txt): pose world-to-camera, quaternion
// written qw qx qy qz, principal points in COLMAP's pixel convention (first pixel centre at
// (0.5, 0.5)). Ids are written 1-based (g3ar id + 1), as COLMAP numbers them.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <string>
#include <utility>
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
  // 2-D points, first pixel centre at (0, 0) (files hold COLMAP's (0.5, 0.5) convention), and the
  // 0-based id of the 3-D point each observes (-1: none; files hold id + 1).
  std::vector<Eigen::Vector2d> points2D;
  std::vector<int64_t> point3D_ids;
};

struct ColmapPoint3D {
  uint64_t point3D_id = 0;  // 0-based (files hold id + 1)
  Eigen::Vector3d xyz = Eigen::Vector3d::Zero();
  std::array<uint8_t, 3> color{};
  double error = 0;  // mean reprojection error, pixels
  std::vector<std::pair<image_t, uint32_t>> track;  // (image id, index into its points2D)
};

// The COLMAP model a camera is written with: PINHOLE without distortion; with it, SIMPLE_RADIAL
// (one focal length, k1), RADIAL (k1, k2) or, when fx != fy, OPENCV. Returns COLMAP's model id.
int ColmapCameraModel(const Camera& camera);
// That model's parameters in COLMAP's order and pixel convention.
std::vector<double> ColmapCameraParams(const Camera& camera);
// Throws std::invalid_argument unless every point's track names an image and a 2-D point of it
// that names the point back, and every image has one point id per 2-D point.
void CheckColmapTracks(const std::vector<ColmapImage>& images, const std::vector<ColmapPoint3D>& points);

// Writes the three files into `folder` (created). Every point's track must name an image and a
// 2-D point of it that names the point back; throws std::invalid_argument otherwise.
void WriteColmapTextModel(const std::filesystem::path& folder, const std::vector<Camera>& cameras,
                          const std::vector<ColmapImage>& images, const std::vector<ColmapPoint3D>& points = {});

struct ColmapModel {
  std::vector<Camera> cameras;  // g3ar ids (COLMAP id - 1), integer-centre convention
  std::vector<ColmapImage> images;
  std::vector<ColmapPoint3D> points;
  size_t num_points = 0;  // points.size()
};

// Reads cameras.txt, images.txt (with their 2-D points) and points3D.txt (optional) of `folder`
// (SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV cameras). Throws naming the file and
// line of anything it cannot read.
ColmapModel ReadColmapTextModel(const std::filesystem::path& folder);

// The parameter count of a COLMAP camera model id this reader knows (0-4); throws otherwise.
int ColmapModelNumParams(int model, const std::string& source);
// A camera from a COLMAP model id, size and parameters (1-based id), converted to g3ar's ids and
// integer-centre convention.
Camera CameraFromColmap(uint32_t colmap_id, int model, int width, int height, const std::vector<double>& params);

}  // namespace g3ar
