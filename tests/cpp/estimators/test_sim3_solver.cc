#include <random>

#include <catch2/catch.hpp>

#include "g3ar/estimators/sim3_solver.h"
#include "test_utils.h"

using namespace g3ar;
using Catch::Matchers::Contains;

namespace {

struct Correspondences {
  Points3d source, target;
  Sim3d target_from_source;
};

// Points in a 10-unit box; target = T source + noise; a fraction replaced by gross outliers
// displaced 1-10 units in random directions (wrong depths, mismatched pixels).
Correspondences MakeCorrespondences(size_t n, double noise, double outlier_fraction, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> box(-5.0, 5.0), unit(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 1.0);
  Correspondences c;
  c.target_from_source = testing::RandomSim3(rng, 1.5, 20.0);
  c.source.resize(n, 3);
  c.target.resize(n, 3);
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d x = testing::Draw3(box, rng);
    Eigen::Vector3d y = c.target_from_source * x +
                        noise * testing::Draw3(normal, rng);
    if (unit(rng) < outlier_fraction) {
      const Eigen::Vector3d direction = testing::Draw3(normal, rng).normalized();
      y += direction * (1.0 + 9.0 * unit(rng)) * c.target_from_source.scale;
    }
    c.source.row(i) = x.transpose();
    c.target.row(i) = y.transpose();
  }
  return c;
}

void RequireClose(const Sim3d& estimate, const Sim3d& truth, double rotation_deg, double relative_scale) {
  CAPTURE(estimate, truth);
  REQUIRE(testing::RotationErrorDeg(estimate.rotation, truth.rotation) < rotation_deg);
  REQUIRE(std::abs(estimate.scale / truth.scale - 1.0) < relative_scale);
}

}  // namespace

TEST_CASE("closed form recovers an exact Sim3") {
  const Correspondences c = MakeCorrespondences(50, 0.0, 0.0, 11);
  const Sim3d estimate = SolveSim3ClosedForm(c.source, c.target, Eigen::VectorXd());
  RequireClose(estimate, c.target_from_source, 1e-9, 1e-12);
  REQUIRE((estimate.translation - c.target_from_source.translation).norm() < 1e-9);
  // SE3 on a rigid motion: the scale stays 1.
  Points3d rigid_target = c.source;
  const Rigid3d motion(c.target_from_source.rotation, c.target_from_source.translation);
  for (Eigen::Index i = 0; i < c.source.rows(); ++i) {
    rigid_target.row(i) = (motion * Eigen::Vector3d(c.source.row(i).transpose())).transpose();
  }
  const Sim3d se3 = SolveSim3ClosedForm(c.source, rigid_target, Eigen::VectorXd(), false);
  REQUIRE(se3.scale == 1.0);
  REQUIRE(testing::RotationErrorDeg(se3.rotation, motion.rotation) < 1e-9);
}

TEST_CASE("IRLS (Huber) recovers a Sim3 from 10,000 noisy correspondences with 30% outliers") {
  for (uint64_t seed : {21, 22, 23}) {
    const Correspondences c = MakeCorrespondences(10000, 0.01, 0.30, seed);
    const Sim3d truth = c.target_from_source;
    // Noise and delta are in target units: scale the kernel with the target frame.
    Sim3SolverOptions options;
    options.delta = 0.1 * truth.scale;
    const Sim3Result result = Sim3Solver(options).Solve(c.source, c.target, Eigen::VectorXd());
    RequireClose(result.target_from_source, truth, 0.05, 1e-3);
    REQUIRE(result.stats.points_used == 10000);
    REQUIRE(result.stats.inlier_fraction == Approx(0.70).margin(0.02));
    REQUIRE(result.stats.iterations >= 1);
    // Noise is 0.01 per axis in target units (not scaled by the Sim3): the median residual, about
    // 0.015 (the median of a 3-D Gaussian's length, 1.54 sigma), sits among the inliers. (Bounded
    // by 0.03 * scale, it failed for scales below 0.65: Clang draws other data from the same seeds,
    // as it evaluates the arguments of Eigen::Vector3d(normal(rng), ...) in another order.)
    REQUIRE(result.stats.median_residual < 0.03);
    REQUIRE(result.stats.rms_residual > result.stats.median_residual);
    // Plain least squares on the same data is visibly worse: the robust loop matters.
    const Sim3d plain = SolveSim3ClosedForm(c.source, c.target, Eigen::VectorXd());
    const double plain_scale_error = std::abs(plain.scale / truth.scale - 1.0);
    const double robust_scale_error = std::abs(result.target_from_source.scale / truth.scale - 1.0);
    REQUIRE(robust_scale_error < plain_scale_error);
  }
}

TEST_CASE("confidence threshold drops points below ratio x median confidence") {
  Correspondences c = MakeCorrespondences(1000, 0.0, 0.0, 31);
  Eigen::VectorXd confidence = Eigen::VectorXd::Ones(1000);
  for (int i = 0; i < 100; ++i) {
    c.target.row(i) += Eigen::RowVector3d(50, -30, 20);  // wrong, but flagged unconfident
    confidence[i] = 0.05;
  }
  Sim3SolverOptions options;
  options.kernel = RobustKernel::kNone;
  const Sim3Result result = Sim3Solver(options).Solve(c.source, c.target, confidence);
  REQUIRE(result.stats.points_given == 1000);
  REQUIRE(result.stats.points_used == 900);
  RequireClose(result.target_from_source, c.target_from_source, 1e-9, 1e-12);

  // Two confidences (VGGT-Long): threshold at 0.1 x the smaller median, weights sqrt(c1 c2).
  Eigen::VectorXd target_confidence = Eigen::VectorXd::Constant(1000, 4.0);
  const Sim3Result both =
      Sim3Solver(options).SolveWithConfidences(c.source, c.target, confidence, target_confidence);
  REQUIRE(both.stats.points_used == 900);
}

TEST_CASE("degenerate input gives a clear error, never a silent identity") {
  const Correspondences c = MakeCorrespondences(20, 0.0, 0.0, 41);
  const Sim3Solver solver;
  REQUIRE_THROWS_WITH(solver.Solve(c.source.topRows(2), c.target.topRows(2), Eigen::VectorXd()),
                      Contains("at least 3 correspondences, got 2"));
  Points3d line(10, 3);
  for (int i = 0; i < 10; ++i) line.row(i) << i, 2.0 * i, -i;
  REQUIRE_THROWS_WITH(solver.Solve(line, line, Eigen::VectorXd()), Contains("collinear"));
  Points3d same = Points3d::Constant(10, 3, 1.5);
  REQUIRE_THROWS_WITH(solver.Solve(same, same, Eigen::VectorXd()), Contains("coincide"));
  REQUIRE_THROWS_WITH(solver.Solve(c.source, c.target, Eigen::VectorXd::Zero(20)),
                      Contains("positive weight"));
  Points3d with_nan = c.target;
  with_nan(7, 1) = NAN;
  REQUIRE_THROWS_WITH(solver.Solve(c.source, with_nan, Eigen::VectorXd()),
                      Contains("correspondence 7 has a non-finite coordinate"));
  Eigen::VectorXd bad_weights = Eigen::VectorXd::Ones(20);
  bad_weights[3] = -1;
  REQUIRE_THROWS_WITH(solver.Solve(c.source, c.target, bad_weights), Contains("weight 3 is -1"));
  REQUIRE_THROWS_WITH(solver.Solve(c.source, c.target.topRows(19), Eigen::VectorXd()),
                      Contains("20 source points but 19 target points"));
  Sim3SolverOptions bad;
  bad.delta = 0;
  REQUIRE_THROWS_WITH(Sim3Solver(bad), Contains("delta must be > 0"));
  REQUIRE(RobustKernelFromName("cauchy") == RobustKernel::kCauchy);
  REQUIRE_THROWS_WITH(RobustKernelFromName("tukey"), Contains("unknown robust kernel"));
}
