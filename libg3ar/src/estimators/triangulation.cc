#include "g3ar/estimators/triangulation.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/LU>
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

bool RefinePoint(const std::vector<TriangulationView>& views, Eigen::Vector3d* point, int max_iterations,
                 double loss_scale_px) {
  G3AR_CHECK_ARG(point != nullptr, "RefinePoint needs a point");
  for (size_t k = 0; k < views.size(); ++k) {
    G3AR_CHECK_ARG(views[k].camera != nullptr && views[k].cam_from_world != nullptr,
                   "triangulation view {} has no camera or pose", k);
  }
  if (views.size() < 2 || !point->allFinite()) return false;
  const double scale2 = loss_scale_px * loss_scale_px;
  // The robust cost and, with `normal` given, the reweighted normal equations (IRLS weights of
  // the Cauchy loss, the Jacobian by central differences); infinity when the point is behind a
  // camera or a projection is not finite.
  const auto evaluate = [&](const Eigen::Vector3d& X, Eigen::Matrix3d* normal, Eigen::Vector3d* gradient) {
    if (normal != nullptr) {
      normal->setZero();
      gradient->setZero();
    }
    const double h = 1e-6 * std::max(1.0, X.norm());
    double cost = 0;
    for (const TriangulationView& view : views) {
      const Eigen::Vector3d in_cam = *view.cam_from_world * X;
      if (!(in_cam.z() > 1e-9)) return std::numeric_limits<double>::infinity();
      const Eigen::Vector2d r = view.camera->ImgFromCam(in_cam) - view.pixel;
      const double r2 = r.squaredNorm();
      if (!std::isfinite(r2)) return std::numeric_limits<double>::infinity();
      cost += scale2 > 0 ? scale2 * std::log1p(r2 / scale2) : r2;
      if (normal == nullptr) continue;
      Eigen::Matrix<double, 2, 3> J;
      for (int c = 0; c < 3; ++c) {
        Eigen::Vector3d plus = X, minus = X;
        plus(c) += h;
        minus(c) -= h;
        const Eigen::Vector3d p = *view.cam_from_world * plus, m = *view.cam_from_world * minus;
        if (!(p.z() > 1e-9) || !(m.z() > 1e-9)) return std::numeric_limits<double>::infinity();
        J.col(c) = (view.camera->ImgFromCam(p) - view.camera->ImgFromCam(m)) / (2 * h);
      }
      const double w = scale2 > 0 ? 1.0 / (1.0 + r2 / scale2) : 1.0;
      *normal += w * J.transpose() * J;
      *gradient += w * J.transpose() * r;
    }
    return cost;
  };
  Eigen::Vector3d X = *point;
  Eigen::Matrix3d normal;
  Eigen::Vector3d gradient;
  double cost = evaluate(X, &normal, &gradient);
  if (!std::isfinite(cost)) return false;
  double lambda = 1e-4;
  for (int iteration = 0; iteration < max_iterations; ++iteration) {
    bool improved = false;
    for (int attempt = 0; attempt < 8 && !improved; ++attempt) {
      Eigen::Matrix3d damped = normal;
      damped.diagonal() *= 1 + lambda;
      const Eigen::Vector3d step = damped.partialPivLu().solve(-gradient);
      if (!step.allFinite()) break;
      const Eigen::Vector3d candidate = X + step;
      const double candidate_cost = evaluate(candidate, nullptr, nullptr);
      if (candidate_cost < cost) {
        const bool converged = step.norm() <= 1e-10 * std::max(1.0, X.norm());
        X = candidate;
        lambda = std::max(1e-8, lambda / 10);
        improved = true;
        cost = evaluate(X, &normal, &gradient);
        if (converged || !std::isfinite(cost)) iteration = max_iterations;
      } else {
        lambda *= 10;
      }
    }
    if (!improved) break;
  }
  if (!X.allFinite() || !std::isfinite(cost)) return false;
  *point = X;
  return true;
}

}  // namespace g3ar
