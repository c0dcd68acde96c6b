#include <pybind11/functional.h>

#include "g3ar/refine/global_refinement.h"
#include "helpers.h"

namespace g3ar::bindings {

void BindRefine(py::module_& m) {
  py::enum_<RefineMode> mode(m, "RefineMode");
  mode.value("none", RefineMode::kNone).value("ba", RefineMode::kBundleAdjustment);
  AcceptStringNames(mode, &RefineModeFromName, &RefineModeName);

  py::class_<TriangulationOptions> triangulation(m, "TriangulationOptions");
  triangulation.def(py::init<>())
      .def_readwrite("max_reprojection_px", &TriangulationOptions::max_reprojection_px)
      .def_readwrite("min_angle_deg", &TriangulationOptions::min_angle_deg)
      .def_readwrite("max_pairs", &TriangulationOptions::max_pairs)
      .def("check", &TriangulationOptions::Check);
  MakeDataclass(triangulation);

  py::class_<RefineOptions> options(m, "RefineOptions");
  options.def(py::init<>())
      .def_readwrite("mode", &RefineOptions::mode)
      .def_readwrite("rounds", &RefineOptions::rounds)
      .def_readwrite("max_iterations", &RefineOptions::max_iterations)
      .def_readwrite("first_round_iterations", &RefineOptions::first_round_iterations)
      .def_readwrite("function_tolerance", &RefineOptions::function_tolerance)
      .def_readwrite("max_linear_solver_iterations", &RefineOptions::max_linear_solver_iterations)
      .def_readwrite("max_consecutive_invalid_steps", &RefineOptions::max_consecutive_invalid_steps)
      .def_readwrite("explicit_schur_complement", &RefineOptions::explicit_schur_complement)
      .def_readwrite("track_selection_cell_px", &RefineOptions::track_selection_cell_px)
      .def_readwrite("track_selection_min_per_image", &RefineOptions::track_selection_min_per_image)
      .def_readwrite("track_selection_min_observations", &RefineOptions::track_selection_min_observations)
      .def_readwrite("track_selection_rounds", &RefineOptions::track_selection_rounds)
      .def_readwrite("polish_iterations", &RefineOptions::polish_iterations)
      .def_readwrite("polish_selection_min_observations", &RefineOptions::polish_selection_min_observations)
      .def_readwrite("polish_intrinsics", &RefineOptions::polish_intrinsics)
      .def_readwrite("loss_scale_px", &RefineOptions::loss_scale_px)
      .def_readwrite("robust_rounds", &RefineOptions::robust_rounds)
      .def_readwrite("squared_loss_max_outlier_share", &RefineOptions::squared_loss_max_outlier_share)
      .def_readwrite("max_reprojection_px", &RefineOptions::max_reprojection_px)
      .def_readwrite("triangulation", &RefineOptions::triangulation)
      .def_readwrite("share_intrinsics", &RefineOptions::share_intrinsics)
      .def_readwrite("refine_focal", &RefineOptions::refine_focal)
      .def_readwrite("refine_principal_point", &RefineOptions::refine_principal_point)
      .def_readwrite("refine_distortion", &RefineOptions::refine_distortion)
      .def_readwrite("refine_k2", &RefineOptions::refine_k2)
      .def_readwrite("min_image_inlier_ratio", &RefineOptions::min_image_inlier_ratio)
      .def_readwrite("guided_matching", &RefineOptions::guided_matching)
      .def_readwrite("guided_neighbors", &RefineOptions::guided_neighbors)
      .def_readwrite("guided_min_overlap", &RefineOptions::guided_min_overlap)
      .def_readwrite("guided_max_epipolar_px", &RefineOptions::guided_max_epipolar_px)
      .def_readwrite("guided_min_matches", &RefineOptions::guided_min_matches)
      .def_readwrite("guided_new_tracks", &RefineOptions::guided_new_tracks)
      .def_readwrite("guided_max_reprojection_px", &RefineOptions::guided_max_reprojection_px)
      .def_readwrite("min_image_observations", &RefineOptions::min_image_observations)
      .def_readwrite("register_leftovers", &RefineOptions::register_leftovers)
      .def_readwrite("min_registration_inliers", &RefineOptions::min_registration_inliers)
      .def_readwrite("min_gps_registration_inliers", &RefineOptions::min_gps_registration_inliers)
      .def_readwrite("leftover_partners", &RefineOptions::leftover_partners)
      .def_readwrite("leftover_neighbors", &RefineOptions::leftover_neighbors)
      .def_readwrite("position_prior", &RefineOptions::position_prior)
      .def_readwrite("prior_sigma_horizontal_m", &RefineOptions::prior_sigma_horizontal_m)
      .def_readwrite("prior_sigma_vertical_m", &RefineOptions::prior_sigma_vertical_m)
      .def_readwrite("num_threads", &RefineOptions::num_threads)
      .def("check", &RefineOptions::Check);
  MakeDataclass(options);

  py::class_<TrackStats>(m, "TrackStats")
      .def_readonly("observations", &TrackStats::observations)
      .def_readonly("tracks", &TrackStats::tracks)
      .def_readonly("inconsistent_tracks", &TrackStats::inconsistent_tracks)
      .def_readonly("conflicting_matches", &TrackStats::conflicting_matches)
      .def_readonly("dropped_observations", &TrackStats::dropped_observations);
  py::class_<RefineRound>(m, "RefineRound")
      .def_readonly("robust", &RefineRound::robust)
      .def_readonly("iterations", &RefineRound::iterations)
      .def_readonly("points", &RefineRound::points)
      .def_readonly("observations", &RefineRound::observations)
      .def_readonly("points_refined_alone", &RefineRound::points_refined_alone)
      .def_readonly("initial_rmse_px", &RefineRound::initial_rmse_px)
      .def_readonly("final_rmse_px", &RefineRound::final_rmse_px)
      .def_readonly("outlier_share", &RefineRound::outlier_share)
      .def_readonly("priors", &RefineRound::priors)
      .def_readonly("initial_prior_rmse_m", &RefineRound::initial_prior_rmse_m)
      .def_readonly("final_prior_rmse_m", &RefineRound::final_prior_rmse_m)
      .def_readonly("filtered_observations", &RefineRound::filtered_observations)
      .def_readonly("filtered_points", &RefineRound::filtered_points)
      .def_readonly("held_images", &RefineRound::held_images)
      .def_readonly("local_images", &RefineRound::local_images)
      .def_readonly("solver_message", &RefineRound::solver_message)
      .def_readonly("invalid_steps", &RefineRound::invalid_steps)
      .def_readonly("stopped_early", &RefineRound::stopped_early)
      .def_readonly("failed", &RefineRound::failed)
      .def_readonly("seconds", &RefineRound::seconds);
  py::class_<GuidedMatchingSummary>(m, "GuidedMatchingSummary", "What the refinement's pose-guided matching found.")
      .def_readonly("candidate_pairs", &GuidedMatchingSummary::candidate_pairs)
      .def_readonly("matched_pairs", &GuidedMatchingSummary::matched_pairs)
      .def_readonly("matches", &GuidedMatchingSummary::matches)
      .def_readonly("failed_images", &GuidedMatchingSummary::failed_images)
      .def_readonly("seconds", &GuidedMatchingSummary::seconds);
  py::class_<RefineSummary>(m, "RefineSummary", "What the global refinement did.")
      .def_readonly("applied", &RefineSummary::applied)
      .def_readonly("message", &RefineSummary::message)
      .def_readonly("tracks", &RefineSummary::tracks)
      .def_readonly("cameras", &RefineSummary::cameras)
      .def_readonly("prior_components", &RefineSummary::prior_components)
      .def_readonly("tracks_in_model", &RefineSummary::tracks_in_model)
      .def_readonly("nonfinite_observations", &RefineSummary::nonfinite_observations)
      .def_readonly("triangulated", &RefineSummary::triangulated)
      .def_readonly("points", &RefineSummary::points)
      .def_readonly("observations", &RefineSummary::observations)
      .def_readonly("initial_rmse_px", &RefineSummary::initial_rmse_px)
      .def_readonly("final_rmse_px", &RefineSummary::final_rmse_px)
      .def_readonly("mean_error_px", &RefineSummary::mean_error_px)
      .def_readonly("dense_points_moved", &RefineSummary::dense_points_moved)
      .def_readonly("rounds", &RefineSummary::rounds)
      .def_readonly("guided", &RefineSummary::guided)
      .def_readonly("registered_images", &RefineSummary::registered_images)
      .def_readonly("leftover_spatial_pairs", &RefineSummary::leftover_spatial_pairs)
      .def_readonly("gps_checked_images", &RefineSummary::gps_checked_images)
      .def_readonly("replaced_images", &RefineSummary::replaced_images)
      .def_readonly("weak_images", &RefineSummary::weak_images)
      .def_readonly("unplaced", &RefineSummary::unplaced)
      .def_readonly("seconds", &RefineSummary::seconds);

  m.def(
      "refine_reconstruction",
      [](Reconstruction& reconstruction, const ImageCollection& images, const PairInlierMatches& matches,
         const KeypointSource& keypoints, const RefineOptions& options,
         const std::unordered_map<image_t, Eigen::Vector3d>& position_priors,
         const std::vector<uint32_t>& prior_components, std::function<ImageFeatures(image_t)> features,
         const Matcher* matcher) {
        G3AR_CHECK_ARG(static_cast<bool>(features) == (matcher != nullptr),
                       "refine_reconstruction: pose-guided matching needs both features and matcher");
        PositionPriors priors{position_priors, prior_components};
        const FeatureAccess access{std::move(features), matcher};
        py::gil_scoped_release release;
        return RefineReconstruction(&reconstruction, images, matches, keypoints, options, priors, access);
      },
      py::arg("reconstruction"), py::arg("images"), py::arg("matches"), py::arg("keypoints"),
      py::arg_v("options", RefineOptions(), "RefineOptions()"),
      py::arg_v("position_priors", std::unordered_map<image_t, Eigen::Vector3d>(), "{}"),
      py::arg_v("prior_components", std::vector<uint32_t>(), "[]"), py::arg("features") = py::none(),
      py::arg("matcher") = py::none(),
      "Tracks from the verified matches ({min_id << 32 | max_id: [(keypoint1, keypoint2), ...]}), triangulation and "
      "global bundle adjustment, in place; keypoints(image_id) returns an (N, 2) float32 array. position_priors: "
      "{image_id: camera centre} in the frame of the components listed in prior_components (e.g. GPS in ENU). "
      "features(image_id) -> ImageFeatures and matcher (e.g. FeatureStore.get and its SiftMatcher) enable the "
      "pose-guided matching of options.guided_matching.");
}

}  // namespace g3ar::bindings
