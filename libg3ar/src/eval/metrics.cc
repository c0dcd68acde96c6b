#include "g3ar/eval/metrics.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <unordered_map>

#include <nlohmann/json.hpp>

#include "g3ar/core/atomic_file.h"
#include "g3ar/core/error.h"
#include "g3ar/eval/kd_tree.h"

namespace g3ar {
namespace {

struct Summary {
  double rmse = 0, mean = 0, median = 0, max = 0;
};

Summary Summarize(std::vector<double> values) {
  Summary summary;
  if (values.empty()) return summary;
  double sum = 0, squares = 0;
  for (double v : values) {
    sum += v;
    squares += v * v;
    summary.max = std::max(summary.max, v);
  }
  summary.mean = sum / values.size();
  summary.rmse = std::sqrt(squares / values.size());
  std::sort(values.begin(), values.end());
  const size_t middle = values.size() / 2;
  summary.median = values.size() % 2 ? values[middle] : 0.5 * (values[middle - 1] + values[middle]);
  return summary;
}

constexpr double kRadiansToDegrees = 180.0 / M_PI;

}  // namespace

TrajectoryError ComputeAte(const Points3d& estimated, const Points3d& reference) {
  G3AR_CHECK_ARG(estimated.rows() == reference.rows(),
                 "ATE: {} estimated cameras but {} reference cameras", estimated.rows(),
                 reference.rows());
  TrajectoryError error;
  error.num_cameras = static_cast<size_t>(estimated.rows());
  error.reference_from_estimate =
      SolveSim3ClosedForm(estimated, reference, Eigen::VectorXd(), /*estimate_scale=*/true);
  std::vector<double> distances(estimated.rows());
  for (Eigen::Index i = 0; i < estimated.rows(); ++i) {
    distances[i] = (error.reference_from_estimate * Eigen::Vector3d(estimated.row(i).transpose()) -
                    reference.row(i).transpose())
                       .norm();
  }
  const Summary summary = Summarize(distances);
  error.rmse = summary.rmse;
  error.mean = summary.mean;
  error.median = summary.median;
  error.max = summary.max;
  return error;
}

PoseEvaluation EvaluatePoses(const Reconstruction& estimate,
                             const std::vector<RegisteredImage>& reference) {
  PoseEvaluation evaluation;
  evaluation.num_reference = reference.size();
  G3AR_CHECK_ARG(!reference.empty(), "pose evaluation needs reference cameras");
  std::unordered_map<image_t, const RegisteredImage*> reference_by_id;
  for (const RegisteredImage& image : reference) {
    G3AR_CHECK_ARG(reference_by_id.emplace(image.image_id, &image).second,
                   "reference lists image {} twice", image.image_id);
  }
  std::map<uint32_t, std::vector<std::pair<const RegisteredImage*, const RegisteredImage*>>>
      by_component;
  for (const RegisteredImage& image : estimate.images) {
    const auto it = reference_by_id.find(image.image_id);
    if (it != reference_by_id.end()) by_component[image.component].emplace_back(&image, it->second);
  }
  std::vector<double> center_errors, rotation_errors;
  for (const auto& [component, pairs] : by_component) {
    if (pairs.size() < 3) continue;
    Points3d estimated(pairs.size(), 3), ref(pairs.size(), 3);
    for (size_t k = 0; k < pairs.size(); ++k) {
      estimated.row(k) = pairs[k].first->ProjectionCenter().transpose();
      ref.row(k) = pairs[k].second->ProjectionCenter().transpose();
    }
    Sim3d reference_from_estimate;
    try {
      reference_from_estimate = SolveSim3ClosedForm(estimated, ref, Eigen::VectorXd(), true);
    } catch (const std::invalid_argument&) {
      continue;  // collinear cameras: this component's frame cannot be compared
    }
    evaluation.component_alignments.emplace_back(component, reference_from_estimate);
    ++evaluation.num_components;
    for (size_t k = 0; k < pairs.size(); ++k) {
      const Eigen::Vector3d aligned = reference_from_estimate * Eigen::Vector3d(estimated.row(k).transpose());
      center_errors.push_back((aligned - ref.row(k).transpose()).norm());
      // cam_from_reference = cam_from_estimate * estimate_from_reference (rotation part).
      const Eigen::Quaterniond aligned_rotation =
          pairs[k].first->cam_from_world.rotation * reference_from_estimate.rotation.conjugate();
      rotation_errors.push_back(
          RotationAngleBetween(aligned_rotation, pairs[k].second->cam_from_world.rotation) *
          kRadiansToDegrees);
    }
  }
  evaluation.num_registered = center_errors.size();
  evaluation.coverage =
      static_cast<double>(evaluation.num_registered) / static_cast<double>(evaluation.num_reference);
  const Summary centers = Summarize(center_errors);
  evaluation.ate_rmse = centers.rmse;
  evaluation.ate_mean = centers.mean;
  evaluation.ate_median = centers.median;
  evaluation.ate_max = centers.max;
  const Summary rotations = Summarize(rotation_errors);
  evaluation.rotation_error_mean_deg = rotations.mean;
  evaluation.rotation_error_median_deg = rotations.median;
  evaluation.rotation_error_max_deg = rotations.max;
  return evaluation;
}

ChamferDistance ComputeChamferL1(const Points3d& estimated, const Points3d& reference, int num_threads,
                                 size_t max_queries) {
  G3AR_CHECK_ARG(estimated.rows() > 0 && reference.rows() > 0,
                 "Chamfer distance needs two non-empty clouds ({} and {} points)",
                 estimated.rows(), reference.rows());
  ChamferDistance chamfer;
  chamfer.num_estimated = static_cast<size_t>(estimated.rows());
  chamfer.num_reference = static_cast<size_t>(reference.rows());
  const KdTree3 reference_tree(reference);
  const KdTree3 estimated_tree(estimated);
  const auto queries = [max_queries](const Points3d& points) {
    const auto count = static_cast<size_t>(points.rows());
    if (max_queries == 0 || count <= max_queries) return points;
    const size_t stride = (count + max_queries - 1) / max_queries;
    Points3d thinned(static_cast<Eigen::Index>((count + stride - 1) / stride), 3);
    for (size_t k = 0, row = 0; k < count; k += stride, ++row) {
      thinned.row(static_cast<Eigen::Index>(row)) = points.row(static_cast<Eigen::Index>(k));
    }
    return thinned;
  };
  Eigen::VectorXd distances = reference_tree.NearestDistances(queries(estimated), num_threads);
  chamfer.accuracy = distances.mean();
  chamfer.beyond_2m = static_cast<double>((distances.array() > 2.0).count()) / static_cast<double>(distances.size());
  chamfer.beyond_5m = static_cast<double>((distances.array() > 5.0).count()) / static_cast<double>(distances.size());
  const Eigen::Index mid = distances.size() / 2;
  std::nth_element(distances.data(), distances.data() + mid, distances.data() + distances.size());
  chamfer.accuracy_median = distances[mid];
  chamfer.completeness = estimated_tree.NearestDistances(queries(reference), num_threads).mean();
  chamfer.chamfer_l1 = 0.5 * (chamfer.accuracy + chamfer.completeness);
  return chamfer;
}

std::string PoseEvaluationToJson(const PoseEvaluation& evaluation,
                                 const std::optional<ChamferDistance>& chamfer) {
  nlohmann::ordered_json json;
  json["num_reference"] = evaluation.num_reference;
  json["num_registered"] = evaluation.num_registered;
  json["coverage"] = evaluation.coverage;
  json["num_components"] = evaluation.num_components;
  json["ate"] = {{"rmse", evaluation.ate_rmse},
                 {"mean", evaluation.ate_mean},
                 {"median", evaluation.ate_median},
                 {"max", evaluation.ate_max}};
  json["rotation_error_deg"] = {{"mean", evaluation.rotation_error_mean_deg},
                                {"median", evaluation.rotation_error_median_deg},
                                {"max", evaluation.rotation_error_max_deg}};
  nlohmann::ordered_json alignments = nlohmann::ordered_json::array();
  for (const auto& [component, transform] : evaluation.component_alignments) {
    const Eigen::Vector4d q = QuaternionToWxyz(transform.rotation);
    alignments.push_back({{"component", component},
                          {"scale", transform.scale},
                          {"quat_wxyz", {q[0], q[1], q[2], q[3]}},
                          {"translation",
                           {transform.translation[0], transform.translation[1],
                            transform.translation[2]}}});
  }
  json["reference_from_estimate"] = alignments;
  if (chamfer) {
    json["chamfer"] = {{"accuracy", chamfer->accuracy},
                       {"completeness", chamfer->completeness},
                       {"chamfer_l1", chamfer->chamfer_l1},
                       {"accuracy_median", chamfer->accuracy_median},
                       {"beyond_2m", chamfer->beyond_2m},
                       {"beyond_5m", chamfer->beyond_5m},
                       {"num_estimated", chamfer->num_estimated},
                       {"num_reference", chamfer->num_reference}};
  }
  return json.dump(2);
}

void WriteEvaluationJson(const std::filesystem::path& path, const PoseEvaluation& evaluation,
                         const std::optional<ChamferDistance>& chamfer) {
  WriteFileAtomically(path, PoseEvaluationToJson(evaluation, chamfer) + "\n");
}

}  // namespace g3ar
