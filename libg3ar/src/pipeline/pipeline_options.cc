#include "g3ar/features/sift_matcher.h"
#include "g3ar/pipeline/pipeline_options.h"

#include <cmath>
#include <optional>

#include <nlohmann/json.hpp>

#include "g3ar/core/enum_names.h"
#include "g3ar/core/error.h"
#include "stage_options.h"

// JSON of every option struct the pipeline nests: field names as in C++, enums by their names.
// std::optional<double> is null when unset.
namespace nlohmann {
template <>
struct adl_serializer<std::optional<double>> {
  static void to_json(json& j, const std::optional<double>& value) {
    if (value) {
      j = *value;
    } else {
      j = nullptr;
    }
  }
  static void from_json(const json& j, std::optional<double>& value) {
    if (j.is_null()) {
      value.reset();
    } else {
      value = j.get<double>();
    }
  }
};
}  // namespace nlohmann

namespace g3ar {

#define G3AR_ENUM_JSON(Enum, ToName, FromName)                                         \
  inline void to_json(nlohmann::json& j, Enum value) { j = ToName(value); }          \
  inline void from_json(const nlohmann::json& j, Enum& value) { value = FromName(j.get<std::string>()); }

G3AR_ENUM_JSON(RetrievalMethod, RetrievalMethodName, RetrievalMethodFromName)
G3AR_ENUM_JSON(AlignmentTopology, AlignmentTopologyName, AlignmentTopologyFromName)
G3AR_ENUM_JSON(RefineMode, RefineModeName, RefineModeFromName)
G3AR_ENUM_JSON(RobustKernel, RobustKernelName, RobustKernelFromName)
G3AR_ENUM_JSON(ChunkingMethod, ChunkingMethodName, ChunkingMethodFromName)
#undef G3AR_ENUM_JSON

NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(ImageCollectionOptions, require_files, read_metadata, extensions)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(SiftMatcherOptions, max_image_size, max_features, contrast_threshold,
                                                ratio, guided_ratio, mutual, root_sift, first_octave, coarsest_levels,
                                                reduced_decode)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(MatcherStageOptions, name, max_keypoints, max_image_size, device, half,
                                                turn_images)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(VladOptions, vocabulary_size, descriptors_per_image,
                                                kmeans_iterations, seed, standardize_per_flight)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(GpsRetrieverOptions, max_distance)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(RetrievalStageOptions, method, vlad, gps)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(RetrievalCandidateOptions, k, keep, ratio)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(VerificationOptions, max_epipolar_error, confidence, max_iterations,
                                                grid_size, min_weight, min_matches, guided_matching,
                                                guided_min_inliers, guided_min_inlier_ratio, guided_window,
                                                guided_distance_quantile, guided_neighbours,
                                                guided_neighbour_radius)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(PredictedPropagationOptions, enabled, min_overlap, max_per_image,
                                                max_rounds)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(GraphBuilderOptions, temporal_window, retrieval, propagation,
                                                predicted, reconnect, min_weak_pair_inliers, verification, num_threads,
                                                feature_memory_mb)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(ChunkingStageOptions, partition_budget, chunk_budget, metis_seed,
                                                method, overlap, similarity_neighbours)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(BundleAdjustmentOptions, loss_scale_px, refine_focal,
                                                refine_principal_point, refine_distortion, refine_k2, max_iterations,
                                                function_tolerance, prior_loss_scale, num_threads)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(MapperOptions, min_init_inliers, min_init_angle_deg, max_init_pairs,
                                                min_pnp_inliers, min_pnp_inlier_ratio, min_two_view_inliers,
                                                min_two_view_points, ransac_error_px,
                                                max_reprojection_error_px, min_triangulation_angle_deg,
                                                min_image_observations, min_image_inlier_ratio, local_ba_images,
                                                local_ba_iterations, global_ba_growth, global_ba_iterations,
                                                global_ba_tolerance, final_ba_iterations, final_ba_tolerance,
                                                ba_max_points, intermediate_ba_max_points, bundle_adjustment,
                                                max_models, min_model_fraction, estimate_unknown_focal)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(ClassicalBackboneOptions, mapper, default_focal_factor,
                                                verify_new_pairs, min_common_neighbours, max_new_pairs_per_image,
                                                bridge_pairs_per_image, weak_image_pairs, weak_pair_min_inliers, verification,
                                                confidence_error_px)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(ChunkSchedulerOptions, max_attempts)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(BackboneStageOptions, spec, num_workers, device, classical, scheduler,
                                                simulated_seed, rescue, rescue_anchors, rescue_min_component,
                                                rescue_context)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(Sim3SolverOptions, kernel, delta, max_iterations, tolerance,
                                                confidence_threshold_ratio, estimate_scale)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(PoseGraphOptions, enabled, max_iterations, huber, rotation_weight,
                                                translation_weight, scale_weight)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(ChunkAssemblerOptions, sim3, pixel_stride, min_correspondences,
                                                max_relative_residual, merge_points, point_stride,
                                                min_point_confidence, num_threads, max_alternative_edges,
                                                pose_graph)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(GeoreferenceOptions, huber_m, min_images, min_cross_spread_m)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(TriangulationOptions, max_reprojection_px, min_angle_deg, max_pairs)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(RefineOptions, mode, rounds, max_iterations, first_round_iterations,
                                                function_tolerance, max_linear_solver_iterations,
                                                max_consecutive_invalid_steps, explicit_schur_complement,
                                                track_selection_cell_px, track_selection_min_per_image,
                                                track_selection_min_observations, track_selection_rounds,
                                                polish_iterations, polish_selection_min_observations,
                                                polish_intrinsics, loss_scale_px, robust_rounds,
                                                squared_loss_max_outlier_share, max_reprojection_px,
                                                triangulation, share_intrinsics,
                                                refine_focal, refine_principal_point, refine_distortion, refine_k2,
                                                guided_matching, guided_neighbors, guided_min_overlap,
                                                guided_max_epipolar_px, guided_min_matches, guided_new_tracks,
                                                guided_max_reprojection_px, register_leftovers,
                                                min_registration_inliers, min_gps_registration_inliers, leftover_partners, leftover_neighbors,
                                                min_image_inlier_ratio,
                                                position_prior,
                                                prior_sigma_horizontal_m, prior_sigma_vertical_m,
                                                min_image_observations, num_threads)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(MergeStageOptions, topology, assembler, max_points, georeference,
                                                georeference_options, refine)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(PipelineOptions, preset, images, matcher, features, retrieval, graph,
                                                chunking, backbone, merge, num_threads)

namespace {

// A key the defaults do not have is a typo or an option of another version: say which.
// Whether a JSON number is a whole number in [low, high] (a float such as 95.7, 1e30 or NaN is
// not: nlohmann would truncate or wrap it).
bool WholeNumberIn(const nlohmann::json& value, double low, double high) {
  if (value.is_number_integer()) {
    if (value.is_number_unsigned()) return static_cast<double>(value.get<uint64_t>()) <= high;
    const double v = static_cast<double>(value.get<int64_t>());
    return v >= low && v <= high;
  }
  if (!value.is_number_float()) return false;
  const double v = value.get<double>();
  return std::isfinite(v) && v == std::floor(v) && v >= low && v <= high;
}

// Every given key is an option, and its value has the option's type (the default's JSON type:
// int fields 32-bit, size_t / uint64_t fields non-negative, floats finite; an unset optional
// number takes a number or null), so a wrong value names its key instead of wrapping.
void CheckKnownKeys(const nlohmann::json& given, const nlohmann::json& known, const std::string& prefix) {
  if (!given.is_object() || !known.is_object()) return;
  for (const auto& [key, value] : given.items()) {
    const auto it = known.find(key);
    const std::string name = prefix + key;
    G3AR_CHECK_ARG(it != known.end(), "unknown pipeline option '{}'", name);
    const nlohmann::json& expected = *it;
    const std::string got = value.dump();
    if (expected.is_object()) {
      G3AR_CHECK_ARG(value.is_object(), "pipeline option '{}' must be an object, got {}", name, got);
      CheckKnownKeys(value, expected, name + ".");
    } else if (expected.is_boolean()) {
      G3AR_CHECK_ARG(value.is_boolean(), "pipeline option '{}' must be true or false, got {}", name, got);
    } else if (expected.is_string()) {
      G3AR_CHECK_ARG(value.is_string(), "pipeline option '{}' must be a string, got {}", name, got);
    } else if (expected.is_number_unsigned()) {
      G3AR_CHECK_ARG(WholeNumberIn(value, 0, 9007199254740992.0),
                     "pipeline option '{}' must be a whole number >= 0, got {}", name, got);
    } else if (expected.is_number_integer()) {
      G3AR_CHECK_ARG(WholeNumberIn(value, -2147483648.0, 2147483647.0),
                     "pipeline option '{}' must be a whole number (32-bit), got {}", name, got);
    } else if (expected.is_number_float()) {
      G3AR_CHECK_ARG(value.is_number() && std::isfinite(value.get<double>()),
                     "pipeline option '{}' must be a finite number, got {}", name, got);
    } else if (expected.is_null()) {
      G3AR_CHECK_ARG(value.is_null() || (value.is_number() && std::isfinite(value.get<double>())),
                     "pipeline option '{}' must be a number or null, got {}", name, got);
    } else if (expected.is_array()) {
      G3AR_CHECK_ARG(value.is_array(), "pipeline option '{}' must be a list, got {}", name, got);
    }
  }
}

}  // namespace

const char* RetrievalMethodName(RetrievalMethod method) {
  switch (method) {
    case RetrievalMethod::kVlad:
      return "vlad";
    case RetrievalMethod::kGps:
      return "gps";
    case RetrievalMethod::kNone:
      return "none";
  }
  return "unknown";
}

RetrievalMethod RetrievalMethodFromName(const std::string& name) {
  return EnumFromName(name, std::array{RetrievalMethod::kVlad, RetrievalMethod::kGps, RetrievalMethod::kNone},
                      &RetrievalMethodName, "retrieval method");
}

void RetrievalStageOptions::Check() const {
  vlad.Check();
  gps.Check();
}

void ChunkingStageOptions::Check() const {
  ChunkerOptions::Check();
  G3AR_CHECK_ARG(overlap >= 0 && (method == ChunkingMethod::kGraph || overlap < chunk_budget),
                 "chunking.overlap must be in [0, chunk_budget), got {} (chunk_budget {})", overlap, chunk_budget);
  G3AR_CHECK_ARG(similarity_neighbours >= 1, "chunking.similarity_neighbours must be >= 1, got {}",
                 similarity_neighbours);
}

std::vector<std::string> PipelineOptions::PresetNames() { return {"fast", "paper", "wide-retrieval"}; }

PipelineOptions PipelineOptions::Preset(const std::string& name) {
  PipelineOptions options;
  options.preset = name;
  if (name == "paper") return options;
  if (name == "wide-retrieval") {
    options.graph = GraphBuilderOptions::Preset("wide");
    return options;
  }
  if (name == "fast") {
    // Graph cost per image, measured on `large` (docs/benchmarks.md): SIFT from the image's own
    // resolution with 1,536 features (tau scales to 5.625) and, instead of the paper's propagation
    // candidates, predicted propagation (docs/graph.md: on `small` recall 0.440 -> 0.954 of the
    // pairs with >= 30% overlap for 1.48x the graph's time, 1,024 -> 1,536 features included).
    options.features.max_image_size = 1200;
    options.features.max_features = 1536;
    options.features.first_octave = 0;
    options.graph.retrieval = {30, 5, 3};
    options.graph.temporal_window = 2;
    options.graph.propagation = false;
    options.graph.predicted.enabled = true;
    MapperOptions& mapper = options.backbone.classical.mapper;
    mapper.local_ba_iterations = 3;
    mapper.global_ba_iterations = 5;
    mapper.final_ba_iterations = 20;
    mapper.ba_max_points = 8000;
    mapper.intermediate_ba_max_points = 3000;
    options.merge.assembler.point_stride = 4;
    // The refinement, measured on `large` (`--from merge`, docs/merge.md step 4): no pose-guided
    // matching (there it cost 93 s and left ATE 0.495 m against 0.430 m without), at most 15
    // iterations per round (round 1 118 -> 62 s, 0.430 -> 0.444 m) and the intrinsics held in the
    // polishing round (84 -> 69 s); with all three, one pair of runs: 364 s -> 124 s, 0.443 m.
    RefineOptions& refine = options.merge.refine;
    refine.guided_matching = false;
    refine.max_iterations = 15;
    refine.polish_intrinsics = false;
    return options;
  }
  std::string known;
  for (const std::string& preset : PresetNames()) known += (known.empty() ? "" : " | ") + preset;
  G3AR_THROW_ARG("unknown pipeline preset '{}' ({})", name, known);
}

void PipelineOptions::Check() const {
  images.Check();
  matcher.Check();
  features.Check();
  retrieval.Check();
  graph.Check();
  chunking.Check();
  backbone.Check();
  merge.Check();
  G3AR_CHECK_ARG(num_threads == -1 || num_threads >= 1, "num_threads must be -1 or >= 1, got {}", num_threads);
}

std::string PipelineOptions::ToJson(int indent) const { return nlohmann::json(*this).dump(indent); }

PipelineOptions PipelineOptions::FromJson(const std::string& text) { return FromJson(text, PipelineOptions()); }

PipelineOptions PipelineOptions::FromJson(const std::string& text, const PipelineOptions& base) {
  nlohmann::json json;
  try {
    json = nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& error) {
    G3AR_THROW_ARG("pipeline options: not valid JSON ({})", error.what());
  }
  G3AR_CHECK_ARG(json.is_object(), "pipeline options: expected a JSON object");
  CheckKnownKeys(json, nlohmann::json(PipelineOptions()), "");
  PipelineOptions options;
  try {
    nlohmann::json merged = base;  // the given fields replace the base's, object by object
    merged.merge_patch(json);
    options = merged.get<PipelineOptions>();
  } catch (const nlohmann::json::exception& error) {
    G3AR_THROW_ARG("pipeline options: {}", error.what());
  }
  options.Check();
  return options;
}

std::string StageOptionsJson(const PipelineOptions& options, Stage stage) {
  nlohmann::json json;
  switch (stage) {
    case Stage::kImages:
      json = options.images;
      break;
    case Stage::kGraph: {
      if (options.chunking.method != ChunkingMethod::kGraph) {
        json = {{"graph", "none"}};  // the baselines' chunkings build no proximity graph
        break;
      }
      GraphBuilderOptions graph = options.graph;
      graph.num_threads = -1;
      graph.feature_memory_mb = GraphBuilderOptions().feature_memory_mb;
      json = {{"features", options.features}, {"retrieval", options.retrieval}, {"graph", graph}};
      break;
    }
    case Stage::kChunks: {
      const ChunkingStageOptions& chunking = options.chunking;
      // The graph chunker's fields only, as before the baselines existed (same fingerprints).
      json = {{"partition_budget", chunking.partition_budget}, {"chunk_budget", chunking.chunk_budget},
              {"metis_seed", chunking.metis_seed}};
      if (chunking.method != ChunkingMethod::kGraph) {
        json = {{"method", chunking.method}, {"chunk_budget", chunking.chunk_budget}, {"overlap", chunking.overlap}};
      }
      if (chunking.method == ChunkingMethod::kSimilarity) {
        json["similarity_neighbours"] = chunking.similarity_neighbours;
        json["features"] = options.features;
        json["retrieval"] = options.retrieval;
      }
      break;
    }
    case Stage::kInfer: {
      const BackboneStageOptions& backbone = options.backbone;
      json = {{"spec", backbone.spec}, {"rescue", backbone.rescue}, {"rescue_anchors", backbone.rescue_anchors}};
      if (backbone.rescue_min_component != 1) json["rescue_min_component"] = backbone.rescue_min_component;
      if (backbone.rescue_context != 0) json["rescue_context"] = backbone.rescue_context;
      if (backbone.Kind() == "classical") json["classical"] = backbone.classical;
      if (backbone.Kind() == "simulated") json["simulated_seed"] = backbone.simulated_seed;
      if (backbone.Kind() == "torchscript") json["device"] = backbone.device;  // precision may differ
      break;
    }
    case Stage::kMerge: {
      MergeStageOptions merge = options.merge;
      merge.assembler.num_threads = -1;
      merge.refine.num_threads = -1;
      json = merge;
      break;
    }
  }
  return json.dump();
}

}  // namespace g3ar
