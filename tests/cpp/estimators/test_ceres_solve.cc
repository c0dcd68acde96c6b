// Ceres' Solve that keeps its accepted steps (estimators/ceres_solve.h, internal): on a problem
// whose Jacobian cannot be evaluated below x = 2, Ceres fails after accepted steps and puts back
// where it started; the wrapper keeps the last accepted step. Where Ceres succeeds, or fails
// before any step, the wrapper changes nothing.
#include <cmath>
#include <limits>

#include <catch2/catch.hpp>

#include "estimators/ceres_solve.h"

using namespace g3ar;

namespace {

// r(x) = x^2 - 1 (minimum at x = 1); the Jacobian fails to evaluate below x = 2, the residual never.
class NoJacobianBelowTwo : public ceres::SizedCostFunction<1, 1> {
 public:
  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override {
    const double x = parameters[0][0];
    residuals[0] = x * x - 1;
    if (jacobians == nullptr || jacobians[0] == nullptr) return true;
    if (x < 2) return false;
    jacobians[0][0] = 2 * x;
    return true;
  }
};

ceres::Solver::Options Quiet() {
  ceres::Solver::Options options;
  options.logging_type = ceres::SILENT;
  options.linear_solver_type = ceres::DENSE_QR;
  return options;
}

double Cost(double x) { return 0.5 * (x * x - 1) * (x * x - 1); }

}  // namespace

TEST_CASE("a solve that fails after accepted steps keeps the last of them, where Ceres puts back the start") {
  double x = 10;
  ceres::Problem problem;
  problem.AddResidualBlock(new NoJacobianBelowTwo, nullptr, &x);
  ceres::Solver::Summary plain;
  ceres::Solve(Quiet(), &problem, &plain);
  // Gauss-Newton from 10: 5.05, 2.62, then 1.50, accepted by its cost, where the Jacobian fails.
  REQUIRE(plain.termination_type == ceres::FAILURE);
  REQUIRE_FALSE(plain.IsSolutionUsable());
  REQUIRE(x == 10);  // Ceres dropped its accepted steps

  ceres::Solver::Summary summary;
  const CeresSolveOutcome outcome = SolveKeepingAcceptedSteps(Quiet(), &problem, &summary, "test");
  REQUIRE(summary.termination_type == ceres::FAILURE);
  REQUIRE(outcome.usable);
  REQUIRE(outcome.stopped_early);
  // The last iterate whose Jacobian evaluated: near 2.62, above the failing 1.50.
  REQUIRE(x >= 2);
  REQUIRE(x < 5);
  REQUIRE(std::abs(x - 2.62) < 0.05);
  REQUIRE(outcome.final_cost == Approx(Cost(x)).epsilon(1e-12));
  REQUIRE(outcome.final_cost < summary.initial_cost);
  REQUIRE(summary.initial_cost == Approx(Cost(10)));
}

TEST_CASE("a solve that converges, or fails before any step, is Ceres' own") {
  SECTION("converges") {
    double x = 3, y = 3;  // both start where the Jacobian evaluates and stay above 2 (minimum at 2)
    ceres::Problem first, second;
    struct Shifted : public NoJacobianBelowTwo {
      bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override {
        const double shifted = parameters[0][0] - 2 + std::sqrt(5.0);  // r = (x - 2 + sqrt 5)^2 - 1 - 4
        const double* p[] = {&shifted};
        if (!NoJacobianBelowTwo::Evaluate(p, residuals, jacobians)) return false;
        residuals[0] -= 4;
        return true;
      }
    };
    first.AddResidualBlock(new Shifted, nullptr, &x);
    second.AddResidualBlock(new Shifted, nullptr, &y);
    ceres::Solver::Summary plain, summary;
    ceres::Solve(Quiet(), &first, &plain);
    const CeresSolveOutcome outcome = SolveKeepingAcceptedSteps(Quiet(), &second, &summary, "test");
    REQUIRE(plain.termination_type == ceres::CONVERGENCE);
    REQUIRE(outcome.usable);
    REQUIRE_FALSE(outcome.stopped_early);
    REQUIRE(outcome.invalid_steps == 0);
    REQUIRE(y == x);  // bit for bit
    REQUIRE(std::abs(y - 2) < 1e-6);
    REQUIRE(summary.iterations.size() == plain.iterations.size());
    REQUIRE(outcome.final_cost == summary.final_cost);
  }
  SECTION("fails at the start") {
    double x = 1.5;
    ceres::Problem problem;
    problem.AddResidualBlock(new NoJacobianBelowTwo, nullptr, &x);
    ceres::Solver::Summary summary;
    const CeresSolveOutcome outcome = SolveKeepingAcceptedSteps(Quiet(), &problem, &summary, "test");
    REQUIRE(summary.termination_type == ceres::FAILURE);
    REQUIRE_FALSE(outcome.usable);
    REQUIRE_FALSE(outcome.stopped_early);
    REQUIRE(x == 1.5);
  }
}
