// Evaluation as the paper reports it: ATE of camera centres after a Sim(3) alignment to ground
// truth (RMSE, mean, median), rotation error after the same alignment, camera coverage, and the
// symmetric Chamfer-L1 distance between point clouds; all written as JSON.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "g3ar/core/reconstruction.h"
#include "g3ar/core/sim3.h"
#include "g3ar/estimators/sim3_solver.h"

namespace g3ar {

struct TrajectoryError {
  size_t num_cameras = 0;
  double rmse = 0, mean = 0, median = 0, max = 0;  // camera-centre distances after alignment
  Sim3d reference_from_estimate;                   // the alignment used
};

// Aligns `estimated` centres onto `reference` (least-squares Sim(3), Umeyama, equal weights) and
// measures the residual distances. Needs >= 3 non-collinear cameras.
TrajectoryError ComputeAte(const Points3d& estimated, const Points3d& reference);

struct PoseEvaluation {
  size_t num_reference = 0;   // ground-truth cameras
  size_t num_registered = 0;  // estimated cameras that have ground truth
  double coverage = 0;        // num_registered / num_reference
  size_t num_components = 0;  // components evaluated (each aligned on its own)
  // Centre errors pooled over components, each aligned with its own Sim(3).
  double ate_rmse = 0, ate_mean = 0, ate_median = 0, ate_max = 0;
  // Angle between estimated and reference rotations after alignment, degrees.
  double rotation_error_mean_deg = 0, rotation_error_median_deg = 0, rotation_error_max_deg = 0;
  // Alignment of each evaluated component (index as in Reconstruction::components).
  std::vector<std::pair<uint32_t, Sim3d>> component_alignments;
};

// `reference` holds ground-truth cam_from_world poses keyed by image id (the other fields of
// RegisteredImage are ignored). Components with fewer than 3 matched cameras are not aligned and
// their cameras count as unregistered.
PoseEvaluation EvaluatePoses(const Reconstruction& estimate,
                             const std::vector<RegisteredImage>& reference);

struct ChamferDistance {
  double accuracy = 0;      // mean distance from estimated points to the reference cloud
  double completeness = 0;  // mean distance from reference points to the estimate
  double chamfer_l1 = 0;    // (accuracy + completeness) / 2
  // The estimated points' distances to the reference cloud: median, and the fractions farther
  // than 2 m and 5 m (in the reference's units: how much of an exported cloud is off the surface).
  double accuracy_median = 0;
  double beyond_2m = 0, beyond_5m = 0;
  size_t num_estimated = 0, num_reference = 0;  // points compared in each cloud
};

// Each cloud's distances are measured for at most `max_queries` of its points (a uniform stride;
// 0: all of them), always against the whole other cloud: thinning the cloud searched would add
// its new spacing to every distance (a 1 m ground truth thinned to every third point moved the
// median from 0.49 to 0.82 m and the share beyond 2 m from 0.7% to 1.6%).
ChamferDistance ComputeChamferL1(const Points3d& estimated, const Points3d& reference, int num_threads = -1,
                                 size_t max_queries = 0);

std::string PoseEvaluationToJson(const PoseEvaluation& evaluation,
                                 const std::optional<ChamferDistance>& chamfer = std::nullopt);
void WriteEvaluationJson(const std::filesystem::path& path, const PoseEvaluation& evaluation,
                         const std::optional<ChamferDistance>& chamfer = std::nullopt);

}  // namespace g3ar
