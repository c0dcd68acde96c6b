// Absolute pose (PnP) of a calibrated camera from 2-D / 3-D correspondences: RANSAC with AP3P on
// normalised image coordinates, the consensus set solved again with SQPnP (OpenCV's own re-solve
// uses EPnP, which breaks down on (near-)planar points such as flat terrain; SQPnP is globally
// optimal, planar or not) and optionally refined by Levenberg-Marquardt.
#pragma once

#include <cstddef>
#include <optional>
#include <vector>

#include <Eigen/Core>

#include "g3ar/core/rigid3.h"

namespace g3ar {

struct AbsolutePoseOptions {
  double max_error = 0.004;  // RANSAC threshold in normalised image units (pixels / focal length)
  int max_iterations = 1000;
  double confidence = 0.9999;
  size_t min_inliers = 30;   // fewer RANSAC inliers: no pose
  bool refine = true;        // Levenberg-Marquardt on the inliers
};

// cam_from_world, or nothing when RANSAC fails, keeps fewer than min_inliers or OpenCV throws.
// `rays` are normalised image coordinates (x / z, y / z) of `points`. Throws
// std::invalid_argument when the sizes differ.
std::optional<Rigid3d> EstimateAbsolutePose(const std::vector<Eigen::Vector3d>& points,
                                            const std::vector<Eigen::Vector2d>& rays,
                                            const AbsolutePoseOptions& options);

}  // namespace g3ar
