// Robust Sim(3) between two chunk frames from corresponding 3-D points: confidence-weighted
// closed-form Umeyama, refined by iteratively reweighted least squares with a robust kernel, as
// VGGT-Long aligns its chunks (Huber, delta 0.1 in target-frame units, up to 20 iterations,
// pixels kept when their confidence exceeds 0.1 x the smaller median, weights sqrt(c1 c2)).
#pragma once

#include <string>

#include <Eigen/Core>

#include "g3ar/core/sim3.h"

namespace g3ar {

// N x 3 points, one per row (the layout numpy arrays of shape (N, 3) have).
using Points3d = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;

enum class RobustKernel {
  kNone,    // plain weighted least squares (closed form only)
  kHuber,   // w = 1 if r <= delta else delta / r
  kCauchy,  // w = 1 / (1 + (r / delta)^2)
};
const char* RobustKernelName(RobustKernel kernel);
RobustKernel RobustKernelFromName(const std::string& name);

struct Sim3SolverOptions {
  RobustKernel kernel = RobustKernel::kHuber;  // IRLS weights of the residuals (none: closed form)
  // Kernel scale, in units of the target frame; residuals below it count as inliers.
  double delta = 0.1;
  // Maximum IRLS iterations after the closed-form start.
  int max_iterations = 20;
  // Stop when the robust cost changes by less than tolerance x cost between iterations.
  double tolerance = 1e-9;
  // Points whose confidence is not above ratio x median confidence are dropped (VGGT-Long: 0.1;
  // with two confidences, the smaller of the two medians).
  double confidence_threshold_ratio = 0.1;
  // Solve for the scale (Sim3) or fix it to 1 (SE3, for metric backbones).
  bool estimate_scale = true;
  // Throws std::invalid_argument naming the bad option.
  void Check() const;
};

struct Sim3SolverStats {
  int iterations = 0;         // IRLS iterations run
  bool converged = false;     // tolerance reached before max_iterations
  size_t points_given = 0;    // correspondences passed in
  size_t points_used = 0;     // after the confidence threshold
  double inlier_fraction = 0; // used points with residual <= delta
  double rms_residual = 0;    // sqrt(sum w r^2 / sum w), final confidence x kernel weights
  double median_residual = 0; // median of the used points' residuals (robust fit quality)
  double final_cost = 0;      // robust cost at the solution
};

struct Sim3Result {
  Sim3d target_from_source;
  Sim3SolverStats stats;
};

// Weighted Umeyama: the Sim3 (or SE3) minimising sum_i w_i |target_i - (s R source_i + t)|^2.
// Throws std::invalid_argument on fewer than 3 positively weighted points, non-finite input,
// negative weights, or collinear / coincident point sets.
Sim3d SolveSim3ClosedForm(const Eigen::Ref<const Points3d>& source,
                          const Eigen::Ref<const Points3d>& target,
                          const Eigen::Ref<const Eigen::VectorXd>& weights,
                          bool estimate_scale = true);

class Sim3Solver {
 public:
  explicit Sim3Solver(const Sim3SolverOptions& options = {});
  const Sim3SolverOptions& options() const { return options_; }

  // target ~ T * source. `weights` (N, or empty for all ones) are confidences: points not above
  // confidence_threshold_ratio x their median are dropped, the rest weight the fit.
  Sim3Result Solve(const Eigen::Ref<const Points3d>& source,
                   const Eigen::Ref<const Points3d>& target,
                   const Eigen::Ref<const Eigen::VectorXd>& weights) const;

  // VGGT-Long's rule for two per-point confidences: threshold at ratio x the smaller median,
  // weights sqrt(c_source c_target).
  Sim3Result SolveWithConfidences(const Eigen::Ref<const Points3d>& source,
                                  const Eigen::Ref<const Points3d>& target,
                                  const Eigen::Ref<const Eigen::VectorXd>& source_confidence,
                                  const Eigen::Ref<const Eigen::VectorXd>& target_confidence) const;

 private:
  Sim3Result SolveFiltered(const Eigen::Ref<const Points3d>& source,
                           const Eigen::Ref<const Points3d>& target,
                           const Eigen::VectorXd& weights, size_t points_given) const;

  Sim3SolverOptions options_;
};

}  // namespace g3ar
