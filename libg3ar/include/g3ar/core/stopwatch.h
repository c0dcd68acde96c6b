// Seconds since a time point, for the times stages report (StageRun, stage.json, the graph,
// backbone and refinement statistics).
#pragma once

#include <chrono>

namespace g3ar {

inline double SecondsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

}  // namespace g3ar
