#include "ceres_solve.h"

#include <algorithm>
#include <cstring>
#include <limits>
#include <utility>
#include <vector>

#include "g3ar/core/logging.h"

namespace g3ar {
namespace {

// Logs each iteration and copies the variable parameter blocks after each accepted step. Runs
// after Ceres' own state-updating callback (update_state_every_iteration), so the blocks hold the
// iterate the summary describes.
class LastAcceptedStep : public ceres::IterationCallback {
 public:
  LastAcceptedStep(ceres::Problem* problem, std::string name) : name_(std::move(name)) {
    std::vector<double*> blocks;
    problem->GetParameterBlocks(&blocks);
    size_t size = 0;
    for (double* block : blocks) {
      if (problem->IsParameterBlockConstant(block)) continue;
      blocks_.emplace_back(block, static_cast<size_t>(problem->ParameterBlockSize(block)));
      size += blocks_.back().second;
    }
    copy_.resize(size);
  }

  ceres::CallbackReturnType operator()(const ceres::IterationSummary& iteration) override {
    if (iteration.iteration > 0 && !iteration.step_is_valid) ++invalid_steps_;
    if (LogEnabled(LogLevel::kDebug)) {
      LogDebug("{}: iteration {}: cost {:.6g}{}, trust region radius {:.3g}, {} linear solver iterations ({:.1f} s)",
               name_, iteration.iteration, iteration.cost,
               iteration.iteration == 0         ? ""
               : !iteration.step_is_valid       ? ", invalid step"
               : !iteration.step_is_successful  ? ", step rejected"
                                                : "",
               iteration.trust_region_radius, iteration.linear_solver_iterations,
               iteration.cumulative_time_in_seconds);
    }
    // Iteration 0 is the start; after it the parameters change only with an accepted step.
    if (iteration.iteration > 0 && (!iteration.step_is_successful || !(iteration.cost < cost_))) {
      return ceres::SOLVER_CONTINUE;
    }
    cost_ = iteration.cost;
    accepted_ = iteration.iteration;
    double* out = copy_.data();
    for (const auto& [block, size] : blocks_) {
      std::memcpy(out, block, size * sizeof(double));
      out += size;
    }
    return ceres::SOLVER_CONTINUE;
  }

  void Restore() const {
    const double* in = copy_.data();
    for (const auto& [block, size] : blocks_) {
      std::memcpy(block, in, size * sizeof(double));
      in += size;
    }
  }

  int invalid_steps() const { return invalid_steps_; }
  int accepted() const { return accepted_; }  // the iteration of the copy; 0: the start
  double cost() const { return cost_; }

 private:
  std::string name_;
  std::vector<std::pair<double*, size_t>> blocks_;
  std::vector<double> copy_;
  double cost_ = std::numeric_limits<double>::infinity();
  int accepted_ = -1;
  int invalid_steps_ = 0;
};

}  // namespace

CeresSolveOutcome SolveKeepingAcceptedSteps(ceres::Solver::Options options, ceres::Problem* problem,
                                            ceres::Solver::Summary* summary, const std::string& name) {
  LastAcceptedStep last_accepted(problem, name);
  options.update_state_every_iteration = true;
  options.callbacks.push_back(&last_accepted);
  ceres::Solve(options, problem, summary);
  CeresSolveOutcome outcome;
  outcome.usable = summary->IsSolutionUsable();
  outcome.invalid_steps = last_accepted.invalid_steps();
  outcome.final_cost = summary->final_cost;
  // The costs the callback saw include Summary::fixed_cost, as initial_cost does.
  if (!outcome.usable && summary->termination_type == ceres::FAILURE && last_accepted.accepted() > 0 &&
      last_accepted.cost() < summary->initial_cost) {
    last_accepted.Restore();
    outcome.usable = true;
    outcome.stopped_early = true;
    outcome.final_cost = last_accepted.cost();
  }
  return outcome;
}

}  // namespace g3ar
