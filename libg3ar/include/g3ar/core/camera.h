// Pinhole camera with optional two-coefficient radial distortion, in pixels of the image it
// refers to. OpenCV axes: x right, y down, z forward.
#pragma once

#include <string>

#include <Eigen/Core>

#include "g3ar/core/types.h"

namespace g3ar {

// Where pixel centres lie. Neural backbones index pixels by integers with the first pixel centre
// at (0, 0) and cx = W/2; COLMAP puts the first pixel centre at (0.5, 0.5).
enum class PixelConvention {
  kIntegerCenters,  // first pixel centre at (0, 0)
  kHalfCenters,     // first pixel centre at (0.5, 0.5) (COLMAP)
};

const char* PixelConventionName(PixelConvention convention);
PixelConvention PixelConventionFromName(const std::string& name);

struct Camera {
  camera_t camera_id = kInvalidCameraId;  // id in its model (merged: the image's id)
  int width = 0;   // pixels
  int height = 0;  // pixels
  double fx = 0, fy = 0, cx = 0, cy = 0;  // pinhole K in pixels, cx, cy in `convention`
  // Radial distortion of normalised coordinates: x_d = x (1 + k1 r^2 + k2 r^4).
  double k1 = 0, k2 = 0;
  PixelConvention convention = PixelConvention::kIntegerCenters;  // where pixel centres lie

  // A camera with the given field of view over the image width, principal point in the centre.
  static Camera FromFieldOfView(int width, int height, double horizontal_fov_deg,
                                PixelConvention convention = PixelConvention::kIntegerCenters);
  static Camera FromK(const Eigen::Matrix3d& K, int width, int height,
                      PixelConvention convention = PixelConvention::kIntegerCenters);

  bool HasDistortion() const { return k1 != 0.0 || k2 != 0.0; }
  Eigen::Matrix3d K() const;
  // Throws std::invalid_argument naming the first bad field.
  void Check() const;

  // Projects a point in camera coordinates (z > 0) to pixels.
  Eigen::Vector2d ImgFromCam(const Eigen::Vector3d& point_in_cam) const;
  // Undistorted normalised image coordinates (x/z, y/z) of a pixel (iterative inversion).
  Eigen::Vector2d CamFromImg(const Eigen::Vector2d& pixel) const;

  // The same camera for the image resized by (scale_x, scale_y), convention respected.
  Camera Rescaled(double scale_x, double scale_y, int new_width, int new_height) const;
  // The same camera with its principal point expressed in another pixel convention.
  Camera WithConvention(PixelConvention target) const;
};

}  // namespace g3ar
