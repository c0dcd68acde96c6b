// Bundle adjustment of the classical backbone (Ceres): camera poses, 3-D points and the shared
// intrinsics of each camera (one focal length with a fixed aspect ratio, optionally the principal
// point and the first radial coefficient k1, as COLMAP's SIMPLE_RADIAL) minimise the robust
// reprojection error of every observation, plus optional robust priors on camera centres (GPS in
// a local metric frame).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "g3ar/core/camera.h"
#include "g3ar/core/rigid3.h"

namespace g3ar {

struct BundleObservation {
  uint32_t image = 0;  // index into the poses
  uint32_t point = 0;  // index into the points
  Eigen::Vector2d pixel = Eigen::Vector2d::Zero();
};

// A prior on the centre of camera `image` (e.g. its GPS position in local ENU metres): the
// residual (centre - position) / sigma, axis by axis, under a Huber loss of
// BundleAdjustmentOptions::prior_loss_scale.
struct BundlePositionPrior {
  uint32_t image = 0;  // index into the poses
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  Eigen::Vector3d sigma = Eigen::Vector3d::Ones();  // per axis, > 0
};

struct BundleAdjustmentOptions {
  // Cauchy loss scale in pixels (residuals well above it weigh little); 0: plain least squares.
  double loss_scale_px = 1.0;
  bool refine_focal = true;             // the focal length (one f; fy / fx stays as given)
  bool refine_principal_point = false;  // cx, cy: poorly constrained in a chunk, as in COLMAP
  bool refine_distortion = true;  // k1
  bool refine_k2 = false;         // and k2 (COLMAP's RADIAL), with refine_distortion
  int max_iterations = 50;              // Ceres iterations (the mapper sets its own per adjustment)
  double function_tolerance = 1e-6;     // stop when the cost changes by less than this fraction
  // Huber scale of the position priors' whitened residuals (in sigmas): a GPS fix that far off
  // weighs linearly, not quadratically.
  double prior_loss_scale = 2.0;
  int num_threads = 1;                  // Ceres solver threads
  // Linear solver by the number of variable poses: DENSE_SCHUR up to 30, SPARSE_SCHUR (a direct
  // Cholesky factorization of the reduced camera system) up to this, ITERATIVE_SCHUR with the
  // SCHUR_JACOBI preconditioner above, as COLMAP's max_num_images_direct_sparse_solver (1,000):
  // for a survey whose images all see one another's neighbours the reduced system fills in, and
  // its factorization grows with the cube of the poses.
  int max_direct_sparse_poses = 1000;
  // Conjugate-gradient steps per linear solve of the iterative solver (Ceres' default is 500); a
  // step whose solve does not converge within them is rejected and the trust region shrinks.
  int max_linear_solver_iterations = 200;
  // Invalid steps in a row (a linear solve that failed, or a step that does not lower the model
  // cost) after which Ceres ends the solve, keeping the steps accepted before them
  // (BundleAdjustmentSummary::stopped_early). Ceres' default; COLMAP allows 10. On `large` the
  // iterative solver's second round then stops after 25 iterations instead of 31: 570 s instead
  // of 697 s, cost 547,663 instead of 547,628, the same ATE (0.3497 / 0.3490 m; docs/benchmarks.md).
  int max_consecutive_invalid_steps = 5;
  // The iterative solver's reduced camera system: formed once per step (true; cheaper per
  // conjugate-gradient step) or applied through the Jacobian at each of them (false). Ceres
  // back-substitutes the points of an explicitly formed system only when its conjugate gradients
  // converged, so a solve that reaches max_linear_solver_iterations is an invalid step there,
  // where the implicit form still takes it.
  bool explicit_schur_complement = true;
  void Check() const;
};

// Which parameters stay as they are. The gauge of a full adjustment (a similarity) is fixed by
// one constant pose and, for the scale, the largest translation coordinate of `scale_image`.
struct BundleAdjustmentGauge {
  std::vector<uint32_t> constant_poses;
  int scale_image = -1;              // -1: none
  std::vector<uint32_t> variable_poses;  // non-empty: every other pose is constant (local adjustment)
  bool constant_intrinsics = false;
};

struct BundleAdjustmentSummary {
  // The solver finished without numerical failure, or failed after accepted steps that lowered
  // the cost, which are kept (`stopped_early`).
  bool usable = false;
  // Ceres failed after accepted steps (e.g. more consecutive invalid steps of the iterative linear
  // solver than allowed): the parameters are those of the last accepted step, which Ceres itself
  // would have dropped for the start's.
  bool stopped_early = false;
  std::string message;  // Ceres' termination message
  int iterations = 0;
  int invalid_steps = 0;  // steps whose linear solve failed or did not lower the model cost
  size_t residuals = 0;
  double initial_rmse_px = 0, final_rmse_px = 0;  // of the reprojection residuals alone
  double initial_cost = 0, final_cost = 0;  // Ceres' robust cost (the loss applied), priors included
  size_t priors = 0;                        // position priors on poses the observations reach
  double initial_prior_rmse = 0, final_prior_rmse = 0;  // centre-to-prior distance (metres), RMS
  std::string linear_solver;  // the Ceres linear solver used: DENSE_SCHUR | SPARSE_SCHUR | ITERATIVE_SCHUR
  double seconds = 0;
};

// Adjusts in place. `camera_of_image[i]` is the camera of pose i. Points that no observation
// references and poses that no observation references are left untouched. Throws
// std::invalid_argument on out-of-range indices, non-finite priors or sigmas <= 0. Priors on poses
// no observation references are ignored; where priors hold the gauge, `gauge` may leave it open.
BundleAdjustmentSummary BundleAdjust(const std::vector<BundleObservation>& observations,
                                     const std::vector<uint32_t>& camera_of_image, std::vector<Camera>* cameras,
                                     std::vector<Rigid3d>* cam_from_world, std::vector<Eigen::Vector3d>* points,
                                     const BundleAdjustmentOptions& options, const BundleAdjustmentGauge& gauge = {},
                                     const std::vector<BundlePositionPrior>& priors = {});

}  // namespace g3ar
