#include "g3ar/estimators/sim3_solver.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include <Eigen/Eigenvalues>
#include <Eigen/SVD>

#include "g3ar/core/enum_names.h"
#include "g3ar/core/error.h"

namespace g3ar {
namespace {

// Relative size of the second principal axis below which a point set is collinear.
constexpr double kCollinearityRatio = 1e-10;

void CheckInputs(const Eigen::Ref<const Points3d>& source, const Eigen::Ref<const Points3d>& target,
                 const Eigen::Ref<const Eigen::VectorXd>& weights) {
  const Eigen::Index n = source.rows();
  G3AR_CHECK_ARG(target.rows() == n, "Sim3: {} source points but {} target points", n,
                 target.rows());
  G3AR_CHECK_ARG(weights.size() == 0 || weights.size() == n,
                 "Sim3: {} weights for {} correspondences", weights.size(), n);
  G3AR_CHECK_ARG(n >= 3, "Sim3: needs at least 3 correspondences, got {}", n);
  if (!source.allFinite() || !target.allFinite()) {
    for (Eigen::Index i = 0; i < n; ++i) {
      G3AR_CHECK_ARG(source.row(i).allFinite() && target.row(i).allFinite(),
                     "Sim3: correspondence {} has a non-finite coordinate (NaN or inf)", i);
    }
  }
  if (!weights.allFinite() || (weights.size() > 0 && weights.minCoeff() < 0)) {
    for (Eigen::Index i = 0; i < weights.size(); ++i) {
      G3AR_CHECK_ARG(std::isfinite(weights[i]) && weights[i] >= 0,
                     "Sim3: weight {} is {}; weights must be finite and >= 0", i, weights[i]);
    }
  }
}

double Median(std::vector<double> values) {
  const size_t middle = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + middle, values.end());
  double median = values[middle];
  if (values.size() % 2 == 0) {
    median = 0.5 * (median + *std::max_element(values.begin(), values.begin() + middle));
  }
  return median;
}

double KernelWeight(RobustKernel kernel, double delta, double residual) {
  switch (kernel) {
    case RobustKernel::kNone:
      return 1.0;
    case RobustKernel::kHuber:
      return residual <= delta ? 1.0 : delta / residual;
    case RobustKernel::kCauchy: {
      const double ratio = residual / delta;
      return 1.0 / (1.0 + ratio * ratio);
    }
  }
  return 1.0;
}

double KernelCost(RobustKernel kernel, double delta, double residual) {
  switch (kernel) {
    case RobustKernel::kNone:
      return 0.5 * residual * residual;
    case RobustKernel::kHuber:
      return residual <= delta ? 0.5 * residual * residual : delta * (residual - 0.5 * delta);
    case RobustKernel::kCauchy:
      return 0.5 * delta * delta * std::log1p((residual / delta) * (residual / delta));
  }
  return 0.0;
}

// Weighted moments of a correspondence set in coordinates centred on (source_center,
// target_center): enough for the closed form, and with kSpread for the degeneracy checks.
struct Moments {
  double weight = 0;
  Eigen::Vector3d source = Eigen::Vector3d::Zero();
  Eigen::Vector3d target = Eigen::Vector3d::Zero();
  Eigen::Matrix3d target_source = Eigen::Matrix3d::Zero();  // sum w t s^T
  double source_squared = 0;                                // sum w |s|^2
  Eigen::Matrix3d source_source = Eigen::Matrix3d::Zero();  // sum w s s^T (kSpread)
  Eigen::Matrix3d target_target = Eigen::Matrix3d::Zero();  // sum w t t^T (kSpread)

  template <bool kSpread>
  void Add(double w, const double s[3], const double t[3]) {
    weight += w;
    const double ws[3] = {w * s[0], w * s[1], w * s[2]};
    for (int r = 0; r < 3; ++r) {
      source[r] += ws[r];
      target[r] += w * t[r];
      for (int c = 0; c < 3; ++c) target_source(r, c) += t[r] * ws[c];
    }
    source_squared += ws[0] * s[0] + ws[1] * s[1] + ws[2] * s[2];
    if constexpr (kSpread) {
      for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c) {
          source_source(r, c) += ws[r] * s[c];
          target_target(r, c) += w * t[r] * t[c];
        }
      }
    }
  }
};

// Rejects coincident or collinear point sets from their weighted covariance.
void CheckSpread(const Eigen::Matrix3d& second_moment, const Eigen::Vector3d& first_moment,
                 double weight, const char* which) {
  const Eigen::Vector3d mean = first_moment / weight;
  const Eigen::Matrix3d covariance = second_moment / weight - mean * mean.transpose();
  const Eigen::Vector3d eigenvalues =
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(covariance, Eigen::EigenvaluesOnly)
          .eigenvalues();  // ascending
  G3AR_CHECK_ARG(eigenvalues[2] > 0, "Sim3: all {} points coincide", which);
  G3AR_CHECK_ARG(eigenvalues[1] > kCollinearityRatio * eigenvalues[2],
                 "Sim3: {} points are collinear (principal variances {:.3g}, {:.3g}, {:.3g}); a "
                 "rotation about their line is undetermined",
                 which, eigenvalues[2], eigenvalues[1], eigenvalues[0]);
}

// Umeyama from moments of centred points.
Sim3d UmeyamaFromMoments(const Moments& m, bool estimate_scale) {
  const Eigen::Vector3d mean_source = m.source / m.weight;
  const Eigen::Vector3d mean_target = m.target / m.weight;
  const Eigen::Matrix3d cross = m.target_source - m.weight * mean_target * mean_source.transpose();
  const double source_variance = m.source_squared - m.weight * mean_source.squaredNorm();
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(cross, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Vector3d signs(1, 1, 1);
  if (svd.matrixU().determinant() * svd.matrixV().determinant() < 0) signs[2] = -1;
  const Eigen::Matrix3d rotation = svd.matrixU() * signs.asDiagonal() * svd.matrixV().transpose();
  double scale = 1.0;
  if (estimate_scale) {
    scale = svd.singularValues().dot(signs) / source_variance;
    G3AR_CHECK_ARG(std::isfinite(scale) && scale > 0,
                   "Sim3: degenerate correspondences (estimated scale {})", scale);
  }
  const Eigen::Vector3d translation = mean_target - scale * rotation * mean_source;
  return Sim3d(scale, Eigen::Quaterniond(rotation), translation);
}

// A correspondence set viewed in coordinates centred on its weighted centroids, so that one-pass
// moments stay accurate far from the origin.
class CenteredCorrespondences {
 public:
  CenteredCorrespondences(const Eigen::Ref<const Points3d>& source,
                          const Eigen::Ref<const Points3d>& target, const Eigen::VectorXd& weights)
      : weights_(weights), data_(6 * static_cast<size_t>(source.rows())) {
    const double total = weights.sum();
    source_center_ = (source.transpose() * weights) / total;
    target_center_ = (target.transpose() * weights) / total;
    // Interleaved (s, t) per point: one sequential stream for every pass.
    double* out = data_.data();
    for (Eigen::Index i = 0; i < source.rows(); ++i, out += 6) {
      for (int k = 0; k < 3; ++k) {
        out[k] = source(i, k) - source_center_[k];
        out[3 + k] = target(i, k) - target_center_[k];
      }
    }
  }

  Eigen::Index size() const { return weights_.size(); }
  const double* source(Eigen::Index i) const { return data_.data() + 6 * i; }
  const double* target(Eigen::Index i) const { return data_.data() + 6 * i + 3; }
  // Moments with the given per-point weights, spread checked; the closed-form fit.
  Sim3d InitialFit(bool estimate_scale) const {
    Moments moments;
    for (Eigen::Index i = 0; i < size(); ++i) moments.Add<true>(weights_[i], source(i), target(i));
    CheckSpread(moments.source_source, moments.source, moments.weight, "source");
    CheckSpread(moments.target_target, moments.target, moments.weight, "target");
    return UmeyamaFromMoments(moments, estimate_scale);
  }
  // target = T'(source - c_s) + c_t as one transform.
  Sim3d Uncenter(const Sim3d& centered) const {
    return Sim3d(1.0, Eigen::Quaterniond::Identity(), target_center_) * centered *
           Sim3d(1.0, Eigen::Quaterniond::Identity(), -source_center_);
  }

 private:
  const Eigen::VectorXd& weights_;
  std::vector<double> data_;
  Eigen::Vector3d source_center_, target_center_;
};

struct FinalStats {
  double weighted_squares = 0, weight_sum = 0;
  Eigen::Index inliers = 0;
  std::vector<double> residuals;
};

// One pass under transform `t`: the robust cost, and either the reweighted moments for the next
// fit (`next`) or the final statistics (`final_stats`). Templated on the kernel so the per-point
// loop has no branch on it.
template <RobustKernel kKernel>
double EvaluatePass(const CenteredCorrespondences& points, const Eigen::VectorXd& weights,
                    double delta, const Sim3d& t, Moments* next, FinalStats* final_stats) {
  const Eigen::Matrix3d sr = t.scale * t.rotation.toRotationMatrix();
  const Eigen::Vector3d tr = t.translation;
  double cost = 0;
  Moments local;  // accumulated in registers, not through the pointer
  const Eigen::Index n = points.size();
  for (Eigen::Index i = 0; i < n; ++i) {
    const double* s = points.source(i);
    const double* d = points.target(i);
    const double e0 = d[0] - (sr(0, 0) * s[0] + sr(0, 1) * s[1] + sr(0, 2) * s[2] + tr[0]);
    const double e1 = d[1] - (sr(1, 0) * s[0] + sr(1, 1) * s[1] + sr(1, 2) * s[2] + tr[1]);
    const double e2 = d[2] - (sr(2, 0) * s[0] + sr(2, 1) * s[1] + sr(2, 2) * s[2] + tr[2]);
    const double residual = std::sqrt(e0 * e0 + e1 * e1 + e2 * e2);
    cost += weights[i] * KernelCost(kKernel, delta, residual);
    const double w = weights[i] * KernelWeight(kKernel, delta, residual);
    if (next != nullptr) local.Add<false>(w, s, d);
    if (final_stats != nullptr) {
      final_stats->weighted_squares += w * residual * residual;
      final_stats->weight_sum += w;
      final_stats->inliers += residual <= delta ? 1 : 0;
      final_stats->residuals[i] = residual;
    }
  }
  if (next != nullptr) *next = local;
  return cost;
}

double Evaluate(RobustKernel kernel, const CenteredCorrespondences& points,
                const Eigen::VectorXd& weights, double delta, const Sim3d& t, Moments* next,
                FinalStats* final_stats) {
  switch (kernel) {
    case RobustKernel::kNone:
      return EvaluatePass<RobustKernel::kNone>(points, weights, delta, t, next, final_stats);
    case RobustKernel::kHuber:
      return EvaluatePass<RobustKernel::kHuber>(points, weights, delta, t, next, final_stats);
    case RobustKernel::kCauchy:
      return EvaluatePass<RobustKernel::kCauchy>(points, weights, delta, t, next, final_stats);
  }
  return 0.0;
}

}  // namespace

const char* RobustKernelName(RobustKernel kernel) {
  switch (kernel) {
    case RobustKernel::kNone:
      return "none";
    case RobustKernel::kHuber:
      return "huber";
    case RobustKernel::kCauchy:
      return "cauchy";
  }
  return "unknown";
}

RobustKernel RobustKernelFromName(const std::string& name) {
  return EnumFromName(name, std::array{RobustKernel::kNone, RobustKernel::kHuber, RobustKernel::kCauchy},
                      &RobustKernelName, "robust kernel");
}

void Sim3SolverOptions::Check() const {
  G3AR_CHECK_ARG(std::isfinite(delta) && delta > 0, "Sim3SolverOptions.delta must be > 0, got {}",
                 delta);
  G3AR_CHECK_ARG(max_iterations >= 0, "Sim3SolverOptions.max_iterations must be >= 0, got {}",
                 max_iterations);
  G3AR_CHECK_ARG(std::isfinite(tolerance) && tolerance >= 0,
                 "Sim3SolverOptions.tolerance must be >= 0, got {}", tolerance);
  G3AR_CHECK_ARG(std::isfinite(confidence_threshold_ratio) && confidence_threshold_ratio >= 0 &&
                     confidence_threshold_ratio < 1,
                 "Sim3SolverOptions.confidence_threshold_ratio must be in [0, 1), got {}",
                 confidence_threshold_ratio);
}

Sim3d SolveSim3ClosedForm(const Eigen::Ref<const Points3d>& source,
                          const Eigen::Ref<const Points3d>& target,
                          const Eigen::Ref<const Eigen::VectorXd>& weights, bool estimate_scale) {
  CheckInputs(source, target, weights);
  const Eigen::VectorXd w =
      weights.size() == 0 ? Eigen::VectorXd::Ones(source.rows()) : Eigen::VectorXd(weights);
  const Eigen::Index positive = (w.array() > 0).count();
  G3AR_CHECK_ARG(positive >= 3, "Sim3: only {} correspondences have a positive weight (need 3)",
                 positive);
  const CenteredCorrespondences centered(source, target, w);
  return centered.Uncenter(centered.InitialFit(estimate_scale));
}

Sim3Solver::Sim3Solver(const Sim3SolverOptions& options) : options_(options) { options_.Check(); }

Sim3Result Sim3Solver::Solve(const Eigen::Ref<const Points3d>& source,
                             const Eigen::Ref<const Points3d>& target,
                             const Eigen::Ref<const Eigen::VectorXd>& weights) const {
  CheckInputs(source, target, weights);
  const Eigen::Index n = source.rows();
  if (weights.size() == 0) {
    return SolveFiltered(source, target, Eigen::VectorXd::Ones(n), n);
  }
  const double threshold =
      options_.confidence_threshold_ratio *
      Median(std::vector<double>(weights.data(), weights.data() + weights.size()));
  std::vector<Eigen::Index> keep;
  keep.reserve(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    if (weights[i] > threshold && weights[i] > 0) keep.push_back(i);
  }
  if (static_cast<Eigen::Index>(keep.size()) == n) return SolveFiltered(source, target, weights, n);
  Points3d kept_source(keep.size(), 3), kept_target(keep.size(), 3);
  Eigen::VectorXd kept_weights(keep.size());
  for (size_t k = 0; k < keep.size(); ++k) {
    kept_source.row(k) = source.row(keep[k]);
    kept_target.row(k) = target.row(keep[k]);
    kept_weights[k] = weights[keep[k]];
  }
  return SolveFiltered(kept_source, kept_target, kept_weights, n);
}

Sim3Result Sim3Solver::SolveWithConfidences(
    const Eigen::Ref<const Points3d>& source, const Eigen::Ref<const Points3d>& target,
    const Eigen::Ref<const Eigen::VectorXd>& source_confidence,
    const Eigen::Ref<const Eigen::VectorXd>& target_confidence) const {
  const Eigen::Index n = source.rows();
  G3AR_CHECK_ARG(source_confidence.size() == n && target_confidence.size() == n,
                 "Sim3: {} correspondences but {} / {} confidences", n, source_confidence.size(),
                 target_confidence.size());
  CheckInputs(source, target, source_confidence);
  CheckInputs(source, target, target_confidence);
  const auto median = [](const Eigen::Ref<const Eigen::VectorXd>& values) {
    return Median(std::vector<double>(values.data(), values.data() + values.size()));
  };
  const double threshold = options_.confidence_threshold_ratio *
                           std::min(median(source_confidence), median(target_confidence));
  std::vector<Eigen::Index> keep;
  keep.reserve(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    if (source_confidence[i] > threshold && target_confidence[i] > threshold) keep.push_back(i);
  }
  Points3d kept_source(keep.size(), 3), kept_target(keep.size(), 3);
  Eigen::VectorXd kept_weights(keep.size());
  for (size_t k = 0; k < keep.size(); ++k) {
    kept_source.row(k) = source.row(keep[k]);
    kept_target.row(k) = target.row(keep[k]);
    kept_weights[k] = std::sqrt(source_confidence[keep[k]] * target_confidence[keep[k]]);
  }
  return SolveFiltered(kept_source, kept_target, kept_weights, n);
}

Sim3Result Sim3Solver::SolveFiltered(const Eigen::Ref<const Points3d>& source,
                                     const Eigen::Ref<const Points3d>& target,
                                     const Eigen::VectorXd& weights, size_t points_given) const {
  const Eigen::Index n = source.rows();
  const Eigen::Index positive = (weights.array() > 0).count();
  G3AR_CHECK_ARG(positive >= 3,
                 "Sim3: only {} of {} correspondences pass the confidence threshold with a "
                 "positive weight (need 3)",
                 positive, points_given);
  Sim3Result result;
  result.stats.points_given = points_given;
  result.stats.points_used = static_cast<size_t>(n);

  const CenteredCorrespondences points(source, target, weights);
  Sim3d transform = points.InitialFit(options_.estimate_scale);
  const RobustKernel kernel = options_.kernel;
  const double delta = options_.delta;

  if (kernel == RobustKernel::kNone) {
    result.stats.converged = true;
  } else {
    Moments moments;
    double cost = Evaluate(kernel, points, weights, delta, transform, &moments, nullptr);
    for (int iteration = 0; iteration < options_.max_iterations; ++iteration) {
      transform = UmeyamaFromMoments(moments, options_.estimate_scale);
      moments = Moments();
      const double new_cost = Evaluate(kernel, points, weights, delta, transform, &moments, nullptr);
      result.stats.iterations = iteration + 1;
      const bool converged = std::abs(cost - new_cost) <= options_.tolerance * new_cost;
      cost = new_cost;
      if (converged) {
        result.stats.converged = true;
        break;
      }
    }
  }

  FinalStats final_stats;
  final_stats.residuals.resize(n);
  result.stats.final_cost = Evaluate(kernel, points, weights, delta, transform, nullptr, &final_stats);
  result.stats.inlier_fraction = static_cast<double>(final_stats.inliers) / static_cast<double>(n);
  result.stats.rms_residual = final_stats.weight_sum > 0
                                  ? std::sqrt(final_stats.weighted_squares / final_stats.weight_sum)
                                  : 0.0;
  result.stats.median_residual = Median(std::move(final_stats.residuals));
  result.target_from_source = points.Uncenter(transform);
  return result;
}

}  // namespace g3ar
