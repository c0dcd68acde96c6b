// Ceres' Solve for the long adjustments: progress at debug level, and a failure late in a run does
// not throw away the steps it had accepted.
#pragma once

#include <string>

#include <ceres/ceres.h>

namespace g3ar {

struct CeresSolveOutcome {
  // Ceres' own verdict (Summary::IsSolutionUsable), or a failure after accepted steps that lowered
  // the cost, which are kept (`stopped_early`).
  bool usable = false;
  // Ceres ended in FAILURE (e.g. more consecutive invalid steps than allowed, or an evaluation
  // that failed at an accepted point) after accepted steps: the parameters are those of the last
  // step it accepted. Ceres itself would have put back those it started from.
  bool stopped_early = false;
  int invalid_steps = 0;  // whose linear solve failed or did not lower the model cost
  double final_cost = 0;  // of the parameters left in the problem (Summary::final_cost otherwise)
};

// Solves `problem` with `options` (whose update_state_every_iteration and callbacks it extends) and
// logs every iteration at debug level as "`name`: iteration ...". Copies the variable parameter
// blocks after each accepted step: the memory of one more copy of them.
CeresSolveOutcome SolveKeepingAcceptedSteps(ceres::Solver::Options options, ceres::Problem* problem,
                                            ceres::Solver::Summary* summary, const std::string& name);

}  // namespace g3ar
