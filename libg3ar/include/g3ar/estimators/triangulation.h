// Triangulation of a point seen by several calibrated views: the linear (DLT) solution from
// normalised image coordinates, the angle between rays, and a robust multi-view triangulation
// that picks the pair of views most others agree with before solving from all that agree (a
// wrong observation in a track must not pull the point towards itself), as COLMAP's
// EstimateTriangulation does with RANSAC over view pairs.
#pragma once

#include <cstdint>
#include <optional>
#include <vector>

#include <Eigen/Core>

#include "g3ar/core/camera.h"
#include "g3ar/core/rigid3.h"

namespace g3ar {

// The point whose projections through `poses` (cam_from_world) best match the normalised image
// coordinates `rays` in the algebraic sense; NaN when it lies at infinity. Throws
// std::invalid_argument for fewer than two views or sizes that differ.
Eigen::Vector3d TriangulateDlt(const std::vector<Matrix3x4d>& poses, const std::vector<Eigen::Vector2d>& rays);

// Angle (radians) between the rays from two camera centres to a point.
double RayAngle(const Eigen::Vector3d& point, const Eigen::Vector3d& center1, const Eigen::Vector3d& center2);

// One observation of a point: the view's camera and pose and the pixel (in the camera's
// convention) where the point was seen.
struct TriangulationView {
  const Camera* camera = nullptr;
  const Rigid3d* cam_from_world = nullptr;
  Eigen::Vector2d pixel = Eigen::Vector2d::Zero();
};

struct TriangulationOptions {
  double max_reprojection_px = 4.0;  // an observation agrees within this error (COLMAP: 4)
  double min_angle_deg = 1.5;        // the widest angle between agreeing rays (COLMAP's mapper: 1.5)
  int max_pairs = 45;                // view pairs tried with more than 10 views (all pairs with fewer)
  void Check() const;
};

struct TriangulatedPoint {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  std::vector<uint8_t> inlier;  // per view: within the error, in front of the camera
  size_t num_inliers = 0;
  double max_angle_deg = 0;     // widest angle between two inlier rays
  double mean_error_px = 0;     // over the inliers
};

// Reprojection error in pixels; +infinity when the point is not in front of the camera or a
// value is not finite.
double ReprojectionError(const Camera& camera, const Rigid3d& cam_from_world, const Eigen::Vector3d& point,
                         const Eigen::Vector2d& pixel);

// Nothing when fewer than two views agree on a point or their rays meet at less than the angle.
// Views with a null camera or pose throw std::invalid_argument.
std::optional<TriangulatedPoint> TriangulateRobust(const std::vector<TriangulationView>& views,
                                                   const TriangulationOptions& options = {});

// Moves `point` to lower the reprojection error of `views` with their cameras and poses held: up
// to `max_iterations` damped Gauss-Newton steps (Levenberg-Marquardt), each kept only when it
// lowers the cost, under a Cauchy loss of `loss_scale_px` (0: squared). The point stays as it was
// and false is returned when it is not finite, lies behind a view's camera, or fewer than two
// views are given. Views with a null camera or pose throw std::invalid_argument.
bool RefinePoint(const std::vector<TriangulationView>& views, Eigen::Vector3d* point, int max_iterations = 5,
                 double loss_scale_px = 0);

}  // namespace g3ar
