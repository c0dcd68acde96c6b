#include "merge_report.h"

#include <fstream>

#include <nlohmann/json.hpp>

#include "g3ar/core/binary_io.h"
#include "g3ar/core/error.h"

namespace g3ar {

NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(TrackStats, observations, tracks, inconsistent_tracks, conflicting_matches,
                                                dropped_observations)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(RefineRound, robust, iterations, points, observations,
                                                points_refined_alone, initial_rmse_px,
                                                final_rmse_px, outlier_share, priors, initial_prior_rmse_m,
                                                final_prior_rmse_m,
                                                filtered_observations, filtered_points, held_images, local_images, solver_message,
                                                invalid_steps, stopped_early, failed, seconds)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(GuidedMatchingSummary, candidate_pairs, matched_pairs, matches,
                                                failed_images, seconds)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(RefineSummary, applied, message, tracks, cameras, prior_components,
                                                tracks_in_model,
                                                nonfinite_observations, triangulated, points, observations,
                                                initial_rmse_px, final_rmse_px, mean_error_px, dense_points_moved, rounds, guided,
                                                registered_images, gps_checked_images, replaced_images, weak_images,
                                                leftover_spatial_pairs, unplaced,
                                                seconds)

namespace {

nlohmann::json Sim3Json(const Sim3d& sim3) {
  const Eigen::Quaterniond& q = sim3.rotation;
  return {{"scale", sim3.scale},
          {"rotation_wxyz", {q.w(), q.x(), q.y(), q.z()}},
          {"translation", {sim3.translation.x(), sim3.translation.y(), sim3.translation.z()}}};
}

Sim3d Sim3FromJson(const nlohmann::json& json) {
  const auto q = json.at("rotation_wxyz").get<std::vector<double>>();
  const auto t = json.at("translation").get<std::vector<double>>();
  G3AR_CHECK_ARG(q.size() == 4 && t.size() == 3, "merge.json: a Sim(3) needs 4 rotation and 3 translation values");
  return Sim3d(json.at("scale").get<double>(), Eigen::Quaterniond(q[0], q[1], q[2], q[3]), {t[0], t[1], t[2]});
}

AlignmentStatus AlignmentStatusFromName(const std::string& name) {
  for (AlignmentStatus status : {AlignmentStatus::kAligned, AlignmentStatus::kMissingPrediction,
                                 AlignmentStatus::kTooFewPoints, AlignmentStatus::kSolverFailed,
                                 AlignmentStatus::kHighResidual}) {
    if (name == AlignmentStatusName(status)) return status;
  }
  G3AR_THROW_ARG("merge.json: unknown alignment status '{}'", name);
}

nlohmann::json AlignmentsJson(const std::vector<EdgeAlignment>& list) {
  nlohmann::json alignments = nlohmann::json::array();
  for (const EdgeAlignment& a : list) {
    const Sim3SolverStats& s = a.stats;
    alignments.push_back({{"parent_chunk", a.parent_chunk},
                          {"child_chunk", a.child_chunk},
                          {"graph_edge", a.graph_edge},
                          {"shared_images", a.shared_images},
                          {"correspondences", a.correspondences},
                          {"parent_from_child", Sim3Json(a.parent_from_child)},
                          {"relative_residual", std::isfinite(a.relative_residual) ? a.relative_residual : -1.0},
                          {"status", AlignmentStatusName(a.status)},
                          {"message", a.message},
                          {"stats",
                           {{"iterations", s.iterations},
                            {"converged", s.converged},
                            {"points_given", s.points_given},
                            {"points_used", s.points_used},
                            {"inlier_fraction", s.inlier_fraction},
                            {"rms_residual", s.rms_residual},
                            {"median_residual", s.median_residual},
                            {"final_cost", s.final_cost}}}});
  }
  return alignments;
}

std::vector<EdgeAlignment> AlignmentsFromJson(const nlohmann::json& json) {
  std::vector<EdgeAlignment> list;
  for (const nlohmann::json& a : json) {
    EdgeAlignment alignment;
    alignment.parent_chunk = a.at("parent_chunk").get<chunk_t>();
    alignment.child_chunk = a.at("child_chunk").get<chunk_t>();
    alignment.graph_edge = a.at("graph_edge").get<int>();
    alignment.shared_images = a.at("shared_images").get<size_t>();
    alignment.correspondences = a.at("correspondences").get<size_t>();
    alignment.parent_from_child = Sim3FromJson(a.at("parent_from_child"));
    const double residual = a.at("relative_residual").get<double>();
    alignment.relative_residual = residual < 0 ? INFINITY : residual;
    alignment.status = AlignmentStatusFromName(a.at("status").get<std::string>());
    alignment.message = a.at("message").get<std::string>();
    const nlohmann::json& s = a.at("stats");
    alignment.stats.iterations = s.at("iterations").get<int>();
    alignment.stats.converged = s.at("converged").get<bool>();
    alignment.stats.points_given = s.at("points_given").get<size_t>();
    alignment.stats.points_used = s.at("points_used").get<size_t>();
    alignment.stats.inlier_fraction = s.at("inlier_fraction").get<double>();
    alignment.stats.rms_residual = s.at("rms_residual").get<double>();
    alignment.stats.median_residual = s.at("median_residual").get<double>();
    alignment.stats.final_cost = s.at("final_cost").get<double>();
    list.push_back(std::move(alignment));
  }
  return list;
}

}  // namespace

void WriteMergeReport(const std::filesystem::path& path, const MergeResult& merge) {
  nlohmann::json rejected = nlohmann::json::array();
  for (const auto& [chunk, reason] : merge.rejected_predictions) rejected.push_back({{"chunk", chunk}, {"reason", reason}});
  nlohmann::json georeference = nlohmann::json::array();
  for (const GeoreferenceResult& g : merge.georeference) {
    georeference.push_back({{"component", g.component},
                            {"origin_lat_lon_alt", {g.origin.x(), g.origin.y(), g.origin.z()}},
                            {"enu_from_world", Sim3Json(g.enu_from_world)},
                            {"num_images", g.num_images},
                            {"mean_error_m", g.mean_error_m},
                            {"median_error_m", g.median_error_m},
                            {"max_error_m", g.max_error_m}});
  }
  nlohmann::json components = nlohmann::json::array();
  for (const ReconstructionComponent& c : merge.reconstruction.components) {
    components.push_back({{"reference_chunk", c.reference_chunk}, {"chunks", c.chunks}, {"num_images", c.num_images}});
  }
  nlohmann::json pose_graph = nullptr;
  if (merge.pose_graph) {
    const PoseGraphSummary& p = *merge.pose_graph;
    pose_graph = {{"nodes", p.nodes}, {"fixed_nodes", p.fixed_nodes}, {"edges", p.edges}, {"iterations", p.iterations},
                  {"initial_cost", p.initial_cost}, {"final_cost", p.final_cost}, {"converged", p.converged}};
  }
  const nlohmann::json json = {{"num_images", merge.num_images},
                               {"registered", merge.reconstruction.NumImages()},
                               {"points", merge.reconstruction.NumPoints()},
                               {"point_stride", merge.point_stride},
                               {"components", components},
                               {"alignments", AlignmentsJson(merge.alignments)},
                               {"loop_alignments", AlignmentsJson(merge.loop_alignments)},
                               {"pose_graph", pose_graph},
                               {"missing_chunks", merge.missing_chunks},
                               {"rescue_chunks", merge.rescue_chunks},
                               {"rejected_predictions", rejected},
                               {"unplaced_images", merge.unplaced_images},
                               {"georeference", georeference},
                               {"refinement", merge.refinement ? nlohmann::json(*merge.refinement) : nlohmann::json()}};
  WriteTextFile(path, json.dump(2) + "\n");
}

void ReadMergeReport(const std::filesystem::path& path, MergeResult* merge) {
  std::ifstream in(path);
  G3AR_CHECK_ARG(in.good(), "cannot read {}", path.string());
  nlohmann::json json;
  try {
    json = nlohmann::json::parse(in);
    merge->num_images = json.at("num_images").get<size_t>();
    merge->point_stride = json.at("point_stride").get<int>();
    merge->alignments = AlignmentsFromJson(json.at("alignments"));
    merge->loop_alignments.clear();
    if (json.contains("loop_alignments")) merge->loop_alignments = AlignmentsFromJson(json.at("loop_alignments"));
    merge->pose_graph.reset();
    if (json.contains("pose_graph") && !json.at("pose_graph").is_null()) {
      const nlohmann::json& p = json.at("pose_graph");
      PoseGraphSummary summary;
      summary.nodes = p.at("nodes").get<size_t>();
      summary.fixed_nodes = p.at("fixed_nodes").get<size_t>();
      summary.edges = p.at("edges").get<size_t>();
      summary.iterations = p.at("iterations").get<int>();
      summary.initial_cost = p.at("initial_cost").get<double>();
      summary.final_cost = p.at("final_cost").get<double>();
      summary.converged = p.at("converged").get<bool>();
      merge->pose_graph = summary;
    }
    merge->missing_chunks = json.at("missing_chunks").get<std::vector<chunk_t>>();
    merge->rescue_chunks = json.at("rescue_chunks").get<std::vector<chunk_t>>();
    merge->rejected_predictions.clear();
    for (const nlohmann::json& r : json.at("rejected_predictions")) {
      merge->rejected_predictions.emplace_back(r.at("chunk").get<chunk_t>(), r.at("reason").get<std::string>());
    }
    merge->unplaced_images = json.at("unplaced_images").get<std::vector<image_t>>();
    merge->georeference.clear();
    for (const nlohmann::json& g : json.at("georeference")) {
      GeoreferenceResult result;
      result.component = g.at("component").get<uint32_t>();
      const auto origin = g.at("origin_lat_lon_alt").get<std::vector<double>>();
      G3AR_CHECK_ARG(origin.size() == 3, "origin needs 3 values");
      result.origin = {origin[0], origin[1], origin[2]};
      result.enu_from_world = Sim3FromJson(g.at("enu_from_world"));
      result.num_images = g.at("num_images").get<size_t>();
      result.mean_error_m = g.at("mean_error_m").get<double>();
      result.median_error_m = g.at("median_error_m").get<double>();
      result.max_error_m = g.at("max_error_m").get<double>();
      merge->georeference.push_back(result);
    }
    merge->refinement.reset();
    if (json.contains("refinement") && !json.at("refinement").is_null()) {
      merge->refinement = json.at("refinement").get<RefineSummary>();
    }
  } catch (const nlohmann::json::exception& error) {
    G3AR_THROW_ARG("{} is not a merge report g3ar reads ({})", path.string(), error.what());
  }
}

}  // namespace g3ar
