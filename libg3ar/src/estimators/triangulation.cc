#include "g3ar/estimators/triangulation.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/SVD>

#include "g3ar/core/error.h"

namespace g3ar {
namespace {

constexpr double kDegrees = 180.0 / M_PI;

}  // namespace

Eigen::Vector3d TriangulateDlt(const std::vector<Matrix3x4d>& poses, const std::vector<Eigen::Vector2d>& rays) {
  G3AR_CHECK_ARG(poses.size() >= 2 && poses.size() == rays.size(), "triangulation needs two or more views ({} poses, {} rays)",
                 poses.size(), rays.size());
  Eigen::MatrixXd A(2 * poses.size(), 4);
  for (size_t k = 0; k < poses.size(); ++k) {
    A.row(2 * k) = rays[k].x() * poses[k].row(2) - poses[k].row(0);
    A.row(2 * k + 1) = rays[k].y() * poses[k].row(2) - poses[k].row(1);
  }
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(A, Eigen::ComputeFullV);
  const Eigen::Vector4d X = svd.matrixV().col(3);
  if (std::abs(X(3)) < 1e-12) return Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  return X.head<3>() / X(3);
}

double RayAngle(const Eigen::Vector3d& point, const Eigen::Vector3d& center1, const Eigen::Vector3d& center2) {
  const Eigen::Vector3d a = (point - center1).normalized(), b = (point - center2).normalized();
  return std::atan2(a.cross(b).norm(), a.dot(b));
}

void TriangulationOptions::Check() const {
  G3AR_CHECK_ARG(max_reprojection_px > 0 && std::isfinite(max_reprojection_px),
                 "max_reprojection_px must be positive, got {}", max_reprojection_px);
  G3AR_CHECK_ARG(min_angle_deg >= 0 && min_angle_deg < 180, "min_angle_deg must be in [0, 180), got {}", min_angle_deg);
  G3AR_CHECK_ARG(max_pairs > 0, "max_pairs must be positive, got {}", max_pairs);
}

double ReprojectionError(const Camera& camera, const Rigid3d& cam_from_world, const Eigen::Vector3d& point,
                         const Eigen::Vector2d& pixel) {
  const Eigen::Vector3d in_cam = cam_from_world * point;
  if (!(in_cam.z() > 1e-9) || !in_cam.allFinite() || !pixel.allFinite()) {
    return std::numeric_limits<double>::infinity();
  }
  const double error = (camera.ImgFromCam(in_cam) - pixel).norm();
  return std::isfinite(error) ? error : std::numeric_limits<double>::infinity();
}

std::optional<TriangulatedPoint> TriangulateRobust(const std::vector<TriangulationView>& views,
                                                   const TriangulationOptions& options) {
  const size_t m = views.size();
  if (m < 2) return std::nullopt;
  std::vector<Matrix3x4d> poses(m);
  std::vector<Eigen::Vector2d> rays(m);
  std::vector<Eigen::Vector3d> centers(m);
  for (size_t k = 0; k < m; ++k) {
    G3AR_CHECK_ARG(views[k].camera != nullptr && views[k].cam_from_world != nullptr,
                   "triangulation view {} has no camera or pose", k);
    poses[k] = views[k].cam_from_world->ToMatrix3x4();
    rays[k] = views[k].camera->CamFromImg(views[k].pixel);
    centers[k] = views[k].cam_from_world->Inverse().translation;
  }
  const auto solve = [&](const std::vector<size_t>& subset) {
    std::vector<Matrix3x4d> p;
    std::vector<Eigen::Vector2d> r;
    for (size_t k : subset) {
      if (!rays[k].allFinite()) continue;
      p.push_back(poses[k]);
      r.push_back(rays[k]);
    }
    if (p.size() < 2) return Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN()).eval();
    return TriangulateDlt(p, r);
  };
  const auto agreeing = [&](const Eigen::Vector3d& X, std::vector<double>* errors) {
    std::vector<size_t> good;
    for (size_t k = 0; k < m; ++k) {
      const double error = ReprojectionError(*views[k].camera, *views[k].cam_from_world, X, views[k].pixel);
      if (error <= options.max_reprojection_px) {
        good.push_back(k);
        if (errors != nullptr) errors->push_back(error);
      }
    }
    return good;
  };

  std::vector<std::pair<size_t, size_t>> candidates;
  if (m <= 10) {
    for (size_t a = 0; a < m; ++a) {
      for (size_t b = a + 1; b < m; ++b) candidates.emplace_back(a, b);
    }
  } else {
    for (size_t k = 0; k < static_cast<size_t>(options.max_pairs); ++k) {
      const size_t a = (k * 7) % m, b = (a + 1 + (k * 13) % (m - 1)) % m;
      candidates.emplace_back(std::min(a, b), std::max(a, b));
    }
  }
  const double min_angle = options.min_angle_deg / kDegrees;
  std::vector<size_t> best;
  for (const auto& [a, b] : candidates) {
    if (a == b) continue;
    const Eigen::Vector3d X = solve({a, b});
    if (!X.allFinite() || RayAngle(X, centers[a], centers[b]) < min_angle) continue;
    std::vector<size_t> good = agreeing(X, nullptr);
    if (good.size() > best.size()) best = std::move(good);
    if (best.size() == m) break;
  }
  if (best.size() < 2) return std::nullopt;
  const Eigen::Vector3d X = solve(best);
  if (!X.allFinite()) return std::nullopt;
  std::vector<double> errors;
  const std::vector<size_t> good = agreeing(X, &errors);
  if (good.size() < 2) return std::nullopt;
  double widest = 0;
  for (size_t a = 0; a < good.size(); ++a) {
    for (size_t b = a + 1; b < good.size(); ++b) widest = std::max(widest, RayAngle(X, centers[good[a]], centers[good[b]]));
  }
  if (widest < min_angle) return std::nullopt;
  TriangulatedPoint point;
  point.position = X;
  point.inlier.assign(m, 0);
  for (size_t k : good) point.inlier[k] = 1;
  point.num_inliers = good.size();
  point.max_angle_deg = widest * kDegrees;
  double sum = 0;
  for (double e : errors) sum += e;
  point.mean_error_px = sum / static_cast<double>(errors.size());
  return point;
}

}  // namespace g3ar
