#include "g3ar/estimators/bundle_adjustment.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <memory>
#include <mutex>
#include <unordered_set>

#include <ceres/ceres.h>
#include <ceres/product_manifold.h>
#include <glog/logging.h>

#include "ceres_solve.h"
#include "g3ar/core/error.h"

namespace g3ar {
namespace {

// Reprojection error with analytic derivatives. Blocks: camera [f, cx, cy, k1, k2], pose [unit
// quaternion in Eigen's memory order (x, y, z, w), translation], point; the pixel is
// f (1 + k1 r^2 + k2 r^4) (x, a y) + (cx, cy) with (x, y) = P / P_z, P = R X + t, a = fy / fx.
class ReprojectionCost : public ceres::SizedCostFunction<2, 5, 7, 3> {
 public:
  ReprojectionCost(const Eigen::Vector2d& pixel, double aspect) : pixel_(pixel), aspect_(aspect) {}

  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override {
    const double* camera = parameters[0];
    const Eigen::Map<const Eigen::Quaterniond> q(parameters[1]);
    const Eigen::Map<const Eigen::Vector3d> t(parameters[1] + 4);
    const Eigen::Map<const Eigen::Vector3d> X(parameters[2]);
    const Eigen::Matrix3d R = q.toRotationMatrix();
    const Eigen::Vector3d P = R * X + t;
    if (std::abs(P.z()) < 1e-12) return false;
    const double inv_z = 1.0 / P.z();
    const double x = P.x() * inv_z, y = P.y() * inv_z;
    const double f = camera[0], k1 = camera[3], k2 = camera[4];
    const double r2 = x * x + y * y;
    const double d = 1.0 + k1 * r2 + k2 * r2 * r2;
    residuals[0] = f * d * x + camera[1] - pixel_.x();
    residuals[1] = f * aspect_ * d * y + camera[2] - pixel_.y();
    if (jacobians == nullptr) return true;

    // d(u, v) / d(x, y), then / dP.
    const double dd = 2.0 * (k1 + 2.0 * k2 * r2);  // d(d)/d(r2) * 2
    Eigen::Matrix2d J_xy;
    J_xy << f * (d + x * x * dd), f * x * y * dd, f * aspect_ * x * y * dd, f * aspect_ * (d + y * y * dd);
    Eigen::Matrix<double, 2, 3> J_P_xy;
    J_P_xy << inv_z, 0, -x * inv_z, 0, inv_z, -y * inv_z;
    const Eigen::Matrix<double, 2, 3> J_P = J_xy * J_P_xy;

    if (jacobians[0] != nullptr) {
      Eigen::Map<Eigen::Matrix<double, 2, 5, Eigen::RowMajor>> J(jacobians[0]);
      const double r4 = r2 * r2;
      J << d * x, 1, 0, f * x * r2, f * x * r4, aspect_ * d * y, 0, 1, f * aspect_ * y * r2, f * aspect_ * y * r4;
    }
    if (jacobians[1] != nullptr) {
      // R X = X + 2 w (v x X) + 2 v x (v x X) for a unit quaternion (v, w).
      const Eigen::Vector3d v(q.x(), q.y(), q.z());
      const double w = q.w();
      Eigen::Matrix3d X_cross;
      X_cross << 0, -X.z(), X.y(), X.z(), 0, -X.x(), -X.y(), X.x(), 0;
      Eigen::Matrix<double, 3, 4> dP_dq;
      dP_dq.leftCols<3>() = -2.0 * w * X_cross +
                            2.0 * (v.dot(X) * Eigen::Matrix3d::Identity() + v * X.transpose() - 2.0 * X * v.transpose());
      dP_dq.col(3) = 2.0 * v.cross(X);
      Eigen::Map<Eigen::Matrix<double, 2, 7, Eigen::RowMajor>> J(jacobians[1]);
      J.leftCols<4>() = J_P * dP_dq;
      J.rightCols<3>() = J_P;
    }
    if (jacobians[2] != nullptr) {
      Eigen::Map<Eigen::Matrix<double, 2, 3, Eigen::RowMajor>> J(jacobians[2]);
      J = J_P * R;
    }
    return true;
  }

 private:
  Eigen::Vector2d pixel_;
  double aspect_;
};

// A camera centre -R^T t against a position, whitened by sigma per axis.
struct PositionPriorCost {
  PositionPriorCost(const Eigen::Vector3d& position, const Eigen::Vector3d& sigma)
      : position_(position), inverse_sigma_(sigma.cwiseInverse()) {}
  template <typename T>
  bool operator()(const T* pose, T* residuals) const {
    const Eigen::Map<const Eigen::Quaternion<T>> q(pose);
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> t(pose + 4);
    const Eigen::Matrix<T, 3, 1> center = -(q.conjugate() * t);
    for (int axis = 0; axis < 3; ++axis) {
      residuals[axis] = (center[axis] - T(position_[axis])) * T(inverse_sigma_[axis]);
    }
    return true;
  }
  Eigen::Vector3d position_, inverse_sigma_;
};

// Quaternion (x, y, z, w) then translation.
using PoseParameters = std::array<double, 7>;

PoseParameters ToParameters(const Rigid3d& pose) {
  const Eigen::Quaterniond q = pose.rotation.normalized();
  return {q.x(), q.y(), q.z(), q.w(), pose.translation.x(), pose.translation.y(), pose.translation.z()};
}

Rigid3d FromParameters(const PoseParameters& p) {
  return Rigid3d(Eigen::Quaterniond(p[3], p[0], p[1], p[2]), Eigen::Vector3d(p[4], p[5], p[6]));
}

// Ceres reports recoverable solver events (a failed Cholesky step that LM retries with more
// damping) as glog warnings. When the host program has not set glog up, keep only its errors.
void QuietCeresLogging() {
  static std::once_flag once;
  std::call_once(once, [] {
    if (!google::IsGoogleLoggingInitialized()) FLAGS_minloglevel = google::GLOG_ERROR;
  });
}

// The RMS of the blocks' plain residuals (no loss).
double Rmse(ceres::Problem& problem, const std::vector<ceres::ResidualBlockId>& blocks) {
  if (blocks.empty()) return 0.0;
  double cost = 0;
  ceres::Problem::EvaluateOptions options;
  options.apply_loss_function = false;
  options.residual_blocks = blocks;
  std::vector<double> residuals;
  problem.Evaluate(options, &cost, &residuals, nullptr, nullptr);
  return std::sqrt(2 * cost / static_cast<double>(residuals.size()));
}

// RMS distance of the prior poses' centres from their positions.
double PriorRmse(const std::vector<BundlePositionPrior>& priors, const std::vector<PoseParameters>& poses,
                 const std::vector<bool>& used) {
  double sum = 0;
  size_t count = 0;
  for (const BundlePositionPrior& prior : priors) {
    if (!used[prior.image]) continue;
    const PoseParameters& p = poses[prior.image];
    const Eigen::Quaterniond q(p[3], p[0], p[1], p[2]);
    const Eigen::Vector3d center = -(q.conjugate() * Eigen::Vector3d(p[4], p[5], p[6]));
    sum += (center - prior.position).squaredNorm();
    ++count;
  }
  return count > 0 ? std::sqrt(sum / static_cast<double>(count)) : 0.0;
}

}  // namespace

void BundleAdjustmentOptions::Check() const {
  G3AR_CHECK_ARG(loss_scale_px >= 0 && std::isfinite(loss_scale_px), "loss_scale_px must be >= 0, got {}",
                 loss_scale_px);
  G3AR_CHECK_ARG(max_iterations > 0, "max_iterations must be positive, got {}", max_iterations);
  G3AR_CHECK_ARG(!refine_k2 || refine_distortion, "refine_k2 needs refine_distortion (k2 with k1: RADIAL)");
  G3AR_CHECK_ARG(function_tolerance > 0, "function_tolerance must be positive, got {}", function_tolerance);
  G3AR_CHECK_ARG(num_threads > 0, "num_threads must be positive, got {}", num_threads);
  G3AR_CHECK_ARG(max_direct_sparse_poses >= 0, "max_direct_sparse_poses must be >= 0, got {}", max_direct_sparse_poses);
  G3AR_CHECK_ARG(max_linear_solver_iterations > 0, "max_linear_solver_iterations must be positive, got {}",
                 max_linear_solver_iterations);
  G3AR_CHECK_ARG(max_consecutive_invalid_steps > 0, "max_consecutive_invalid_steps must be positive, got {}",
                 max_consecutive_invalid_steps);
  G3AR_CHECK_ARG(prior_loss_scale > 0 && std::isfinite(prior_loss_scale), "prior_loss_scale must be positive, got {}",
                 prior_loss_scale);
}

BundleAdjustmentSummary BundleAdjust(const std::vector<BundleObservation>& observations,
                                     const std::vector<uint32_t>& camera_of_image, std::vector<Camera>* cameras,
                                     std::vector<Rigid3d>* cam_from_world, std::vector<Eigen::Vector3d>* points,
                                     const BundleAdjustmentOptions& options, const BundleAdjustmentGauge& gauge,
                                     const std::vector<BundlePositionPrior>& priors) {
  options.Check();
  QuietCeresLogging();
  const auto start = std::chrono::steady_clock::now();
  G3AR_CHECK_ARG(camera_of_image.size() == cam_from_world->size(), "{} camera indices for {} poses",
                 camera_of_image.size(), cam_from_world->size());
  for (uint32_t c : camera_of_image) {
    G3AR_CHECK_ARG(c < cameras->size(), "camera index {} out of range ({} cameras)", c, cameras->size());
  }
  for (const BundlePositionPrior& prior : priors) {
    G3AR_CHECK_ARG(prior.image < cam_from_world->size(), "position prior on pose {} out of range ({} poses)",
                   prior.image, cam_from_world->size());
    G3AR_CHECK_ARG(prior.position.allFinite() && prior.sigma.allFinite() && (prior.sigma.array() > 0).all(),
                   "position prior on pose {}: position and sigma must be finite, sigma > 0", prior.image);
  }

  std::vector<std::array<double, 5>> camera_parameters(cameras->size());
  for (size_t c = 0; c < cameras->size(); ++c) {
    const Camera& camera = (*cameras)[c];
    camera_parameters[c] = {camera.fx, camera.cx, camera.cy, camera.k1, camera.k2};
  }
  std::vector<PoseParameters> pose_parameters(cam_from_world->size());
  std::vector<bool> pose_used(cam_from_world->size(), false), camera_used(cameras->size(), false);
  std::vector<bool> point_used(points->size(), false);

  ceres::Problem::Options problem_options;
  problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(problem_options);
  std::unique_ptr<ceres::LossFunction> loss;
  if (options.loss_scale_px > 0) loss = std::make_unique<ceres::CauchyLoss>(options.loss_scale_px);
  std::vector<ceres::ResidualBlockId> reprojection_blocks, prior_blocks;
  reprojection_blocks.reserve(observations.size());

  for (const BundleObservation& observation : observations) {
    G3AR_CHECK_ARG(observation.image < cam_from_world->size() && observation.point < points->size(),
                   "observation (image {}, point {}) out of range ({} poses, {} points)", observation.image,
                   observation.point, cam_from_world->size(), points->size());
    const uint32_t c = camera_of_image[observation.image];
    if (!pose_used[observation.image]) {
      pose_parameters[observation.image] = ToParameters((*cam_from_world)[observation.image]);
      pose_used[observation.image] = true;
    }
    camera_used[c] = true;
    point_used[observation.point] = true;
    const Camera& camera = (*cameras)[c];
    reprojection_blocks.push_back(problem.AddResidualBlock(
        new ReprojectionCost(observation.pixel, camera.fy / camera.fx), loss.get(),
        camera_parameters[c].data(), pose_parameters[observation.image].data(), (*points)[observation.point].data()));
  }
  BundleAdjustmentSummary summary;
  summary.residuals = static_cast<size_t>(problem.NumResiduals());
  ceres::HuberLoss prior_loss(options.prior_loss_scale);
  for (const BundlePositionPrior& prior : priors) {
    if (!pose_used[prior.image]) continue;
    prior_blocks.push_back(problem.AddResidualBlock(
        new ceres::AutoDiffCostFunction<PositionPriorCost, 3, 7>(new PositionPriorCost(prior.position, prior.sigma)),
        &prior_loss, pose_parameters[prior.image].data()));
  }
  summary.priors = prior_blocks.size();
  if (observations.empty()) {
    summary.usable = true;
    return summary;
  }

  // Intrinsics: constant, or a subset of [f, cx, cy, k1, k2].
  std::vector<int> constant_intrinsics;
  if (!options.refine_focal) constant_intrinsics.push_back(0);
  if (!options.refine_principal_point) constant_intrinsics.insert(constant_intrinsics.end(), {1, 2});
  if (!options.refine_distortion) constant_intrinsics.push_back(3);
  if (!options.refine_k2) constant_intrinsics.push_back(4);
  for (size_t c = 0; c < cameras->size(); ++c) {
    if (!camera_used[c]) continue;
    if (gauge.constant_intrinsics || constant_intrinsics.size() == 5) {
      problem.SetParameterBlockConstant(camera_parameters[c].data());
    } else if (!constant_intrinsics.empty()) {
      problem.SetManifold(camera_parameters[c].data(), new ceres::SubsetManifold(5, constant_intrinsics));
    }
  }
  // Poses.
  const std::unordered_set<uint32_t> variable(gauge.variable_poses.begin(), gauge.variable_poses.end());
  size_t variable_poses = 0;  // what the linear solver works on
  for (size_t i = 0; i < cam_from_world->size(); ++i) {
    if (!pose_used[i]) continue;
    const bool constant = (!variable.empty() && variable.count(static_cast<uint32_t>(i)) == 0) ||
                          std::find(gauge.constant_poses.begin(), gauge.constant_poses.end(), i) !=
                              gauge.constant_poses.end();
    double* pose = pose_parameters[i].data();
    variable_poses += constant ? 0 : 1;
    if (constant) {
      problem.SetParameterBlockConstant(pose);
    } else if (static_cast<int>(i) == gauge.scale_image) {
      int largest = 0;
      Eigen::Map<const Eigen::Vector3d>(pose + 4).cwiseAbs().maxCoeff(&largest);
      problem.SetManifold(pose, new ceres::ProductManifold<ceres::EigenQuaternionManifold, ceres::SubsetManifold>(
                                    ceres::EigenQuaternionManifold(), ceres::SubsetManifold(3, {largest})));
    } else {
      problem.SetManifold(pose, new ceres::ProductManifold<ceres::EigenQuaternionManifold, ceres::EuclideanManifold<3>>());
    }
  }

  ceres::Solver::Options solver;
  if (variable_poses <= 30) {
    solver.linear_solver_type = ceres::DENSE_SCHUR;
  } else if (variable_poses <= static_cast<size_t>(options.max_direct_sparse_poses) &&
             ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE)) {
    solver.linear_solver_type = ceres::SPARSE_SCHUR;
  } else {
    solver.linear_solver_type = ceres::ITERATIVE_SCHUR;
    solver.preconditioner_type = ceres::SCHUR_JACOBI;
    // The reduced camera system formed once per step, not applied through the Jacobian at each
    // conjugate-gradient step, and at most 200 of those steps per solve. On city (1,967 poses,
    // 185,688 points, 814k observations; robust cost 619,993 at the start) this solver reached
    // 39,249 in 77 s, the direct sparse one 39,244 in 114 s; the implicit form, 2.6x slower per
    // step, was at 39,556 after 97 s.
    solver.use_explicit_schur_complement = options.explicit_schur_complement;
    solver.max_linear_solver_iterations = options.max_linear_solver_iterations;
  }
  summary.linear_solver = ceres::LinearSolverTypeToString(solver.linear_solver_type);
  solver.max_num_iterations = options.max_iterations;
  solver.function_tolerance = options.function_tolerance;
  solver.gradient_tolerance = 1e-10;
  solver.parameter_tolerance = 1e-8;
  solver.num_threads = options.num_threads;
  solver.logging_type = ceres::SILENT;
  solver.minimizer_progress_to_stdout = false;
  // An invalid step (the linear solve failed, or its step does not lower the model cost) shrinks
  // the trust region; Ceres gives up after max_consecutive_invalid_steps in a row. Before
  // SolveKeepingAcceptedSteps, 5 lost `large`'s second round (FAILURE after 19 iterations and
  // 500 s, and Ceres put back the poses and points it had started from); now the accepted steps
  // stay either way.
  solver.max_num_consecutive_invalid_steps = options.max_consecutive_invalid_steps;

  summary.initial_rmse_px = Rmse(problem, reprojection_blocks);
  summary.initial_prior_rmse = PriorRmse(priors, pose_parameters, pose_used);
  ceres::Solver::Summary result;
  const CeresSolveOutcome outcome = SolveKeepingAcceptedSteps(solver, &problem, &result, "bundle adjustment");
  summary.usable = outcome.usable;
  summary.stopped_early = outcome.stopped_early;
  summary.message = result.message;
  summary.invalid_steps = outcome.invalid_steps;
  summary.iterations = static_cast<int>(result.iterations.size());
  summary.initial_cost = result.initial_cost;
  summary.final_cost = outcome.final_cost;
  if (summary.usable) {
    summary.final_rmse_px = Rmse(problem, reprojection_blocks);
    summary.final_prior_rmse = PriorRmse(priors, pose_parameters, pose_used);
    for (size_t i = 0; i < cam_from_world->size(); ++i) {
      if (pose_used[i]) (*cam_from_world)[i] = FromParameters(pose_parameters[i]);
    }
    for (size_t c = 0; c < cameras->size(); ++c) {
      if (!camera_used[c]) continue;
      Camera& camera = (*cameras)[c];
      const double aspect = camera.fy / camera.fx;
      camera.fx = camera_parameters[c][0];
      camera.fy = aspect * camera.fx;
      camera.cx = camera_parameters[c][1];
      camera.cy = camera_parameters[c][2];
      camera.k1 = camera_parameters[c][3];
      camera.k2 = camera_parameters[c][4];
    }
  }
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return summary;
}

}  // namespace g3ar
