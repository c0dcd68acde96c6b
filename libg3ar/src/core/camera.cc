#include "g3ar/core/camera.h"

#include <cmath>

#include "g3ar/core/enum_names.h"
#include "g3ar/core/error.h"

namespace g3ar {

const char* PixelConventionName(PixelConvention convention) {
  switch (convention) {
    case PixelConvention::kIntegerCenters:
      return "integer_centers";
    case PixelConvention::kHalfCenters:
      return "half_centers";
  }
  return "unknown";
}

PixelConvention PixelConventionFromName(const std::string& name) {
  return EnumFromName(name,
                      std::array{PixelConvention::kIntegerCenters, PixelConvention::kHalfCenters},
                      &PixelConventionName, "pixel convention");
}

Camera Camera::FromFieldOfView(int width, int height, double horizontal_fov_deg,
                               PixelConvention convention) {
  G3AR_CHECK_ARG(width > 0 && height > 0, "image size must be positive, got {}x{}", width,
                 height);
  G3AR_CHECK_ARG(horizontal_fov_deg > 0 && horizontal_fov_deg < 180,
                 "horizontal field of view must be in (0, 180) degrees, got {}",
                 horizontal_fov_deg);
  Camera camera;
  camera.width = width;
  camera.height = height;
  camera.fx = camera.fy = 0.5 * width / std::tan(0.5 * horizontal_fov_deg * M_PI / 180.0);
  camera.convention = convention;
  const double offset = convention == PixelConvention::kHalfCenters ? 0.0 : -0.5;
  camera.cx = 0.5 * width + offset;
  camera.cy = 0.5 * height + offset;
  return camera;
}

Camera Camera::FromK(const Eigen::Matrix3d& K, int width, int height,
                     PixelConvention convention) {
  Camera camera;
  camera.width = width;
  camera.height = height;
  camera.fx = K(0, 0);
  camera.fy = K(1, 1);
  camera.cx = K(0, 2);
  camera.cy = K(1, 2);
  camera.convention = convention;
  G3AR_CHECK_ARG(std::abs(K(0, 1)) < 1e-9 * std::abs(K(0, 0)) && K(1, 0) == 0 && K(2, 0) == 0 &&
                     K(2, 1) == 0 && K(2, 2) == 1,
                 "K must be [[fx 0 cx] [0 fy cy] [0 0 1]] (no skew)");
  camera.Check();
  return camera;
}

Eigen::Matrix3d Camera::K() const {
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  K(0, 0) = fx;
  K(1, 1) = fy;
  K(0, 2) = cx;
  K(1, 2) = cy;
  return K;
}

void Camera::Check() const {
  G3AR_CHECK_ARG(width > 0 && height > 0, "camera {}: image size must be positive, got {}x{}",
                 camera_id, width, height);
  G3AR_CHECK_ARG(std::isfinite(fx) && fx > 0 && std::isfinite(fy) && fy > 0,
                 "camera {}: focal lengths must be finite and positive, got fx={} fy={}",
                 camera_id, fx, fy);
  G3AR_CHECK_ARG(std::isfinite(cx) && std::isfinite(cy),
                 "camera {}: principal point must be finite, got cx={} cy={}", camera_id, cx, cy);
  G3AR_CHECK_ARG(std::isfinite(k1) && std::isfinite(k2),
                 "camera {}: distortion must be finite, got k1={} k2={}", camera_id, k1, k2);
}

Eigen::Vector2d Camera::ImgFromCam(const Eigen::Vector3d& point_in_cam) const {
  const double x = point_in_cam.x() / point_in_cam.z();
  const double y = point_in_cam.y() / point_in_cam.z();
  const double r2 = x * x + y * y;
  const double radial = 1.0 + k1 * r2 + k2 * r2 * r2;
  return Eigen::Vector2d(fx * radial * x + cx, fy * radial * y + cy);
}

Eigen::Vector2d Camera::CamFromImg(const Eigen::Vector2d& pixel) const {
  const double xd = (pixel.x() - cx) / fx;
  const double yd = (pixel.y() - cy) / fy;
  if (!HasDistortion()) return Eigen::Vector2d(xd, yd);
  // Fixed-point inversion of the radial model; converges quickly for aerial lens distortion.
  double x = xd, y = yd;
  for (int iteration = 0; iteration < 100; ++iteration) {
    const double r2 = x * x + y * y;
    const double radial = 1.0 + k1 * r2 + k2 * r2 * r2;
    const double next_x = xd / radial, next_y = yd / radial;
    const double change = std::abs(next_x - x) + std::abs(next_y - y);
    x = next_x;
    y = next_y;
    if (change < 1e-14) break;
  }
  return Eigen::Vector2d(x, y);
}

Camera Camera::Rescaled(double scale_x, double scale_y, int new_width, int new_height) const {
  G3AR_CHECK_ARG(scale_x > 0 && scale_y > 0, "rescale factors must be positive, got {} {}",
                 scale_x, scale_y);
  // Scaling is exact in the half-centre convention, where pixel edges sit at integers.
  Camera out = WithConvention(PixelConvention::kHalfCenters);
  out.width = new_width;
  out.height = new_height;
  out.fx *= scale_x;
  out.fy *= scale_y;
  out.cx *= scale_x;
  out.cy *= scale_y;
  return out.WithConvention(convention);
}

Camera Camera::WithConvention(PixelConvention target) const {
  Camera out = *this;
  if (target == convention) return out;
  const double shift = target == PixelConvention::kHalfCenters ? 0.5 : -0.5;
  out.cx += shift;
  out.cy += shift;
  out.convention = target;
  return out;
}

}  // namespace g3ar
