// Classical backbone benchmark: builds the proximity graph and the chunk plan of a dataset, then
// reconstructs chunks with ClassicalBackbone (one thread) and prints, per chunk, the time,
// images registered, mean reprojection error and, on synthetic surveys, the rotation and
// centre errors after a Sim(3) alignment of the chunk to ground truth.
//   g3ar_bench_classical DATASET [--synthetic PRESET SEED] [--retrieval vlad|gps] [--chunks N]
//                        [--max-size PX] [--features N] [--no-new-pairs] [--sequential N] [--work DIR]
// --sequential N: chunks of N images in frame order (overlap 35) instead of the graph's plan, so
// every chunk (but the last) has exactly N images.
// Feature extraction and the graph are timed apart (they belong to the graph stage); both are
// kept in the work folder and reused by the next run on the same dataset.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <memory>
#include <string>

#include "g3ar/backbone/classical_backbone.h"
#include "g3ar/chunking/chunker.h"
#include "g3ar/core/logging.h"
#include "g3ar/eval/metrics.h"
#include "g3ar/features/sift_matcher.h"
#include "g3ar/synth/survey.h"

using namespace g3ar;
namespace fs = std::filesystem;

namespace {
double Since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}
}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr,
                 "usage: g3ar_bench_classical DATASET [--synthetic PRESET SEED] [--retrieval vlad|gps] "
                 "[--chunks N] [--max-size PX] [--features N] [--no-new-pairs] [--sequential N] [--work DIR]\n");
    return 2;
  }
  const fs::path dataset = argv[1];
  std::string preset, retrieval = "vlad";
  uint64_t seed = 0;
  size_t max_chunks = 1000000;
  int sequential = 0;
  SiftMatcherOptions sift;
  ClassicalBackboneOptions backbone_options;
  fs::path work = fs::temp_directory_path() / "g3ar_bench_classical";
  for (int i = 2; i < argc; ++i) {
    if (std::strcmp(argv[i], "--synthetic") == 0 && i + 2 < argc) {
      preset = argv[++i];
      seed = std::stoull(argv[++i]);
    } else if (std::strcmp(argv[i], "--retrieval") == 0 && i + 1 < argc) {
      retrieval = argv[++i];
    } else if (std::strcmp(argv[i], "--chunks") == 0 && i + 1 < argc) {
      max_chunks = std::stoul(argv[++i]);
    } else if (std::strcmp(argv[i], "--max-size") == 0 && i + 1 < argc) {
      sift.max_image_size = std::stoi(argv[++i]);
    } else if (std::strcmp(argv[i], "--features") == 0 && i + 1 < argc) {
      sift.max_features = std::stoi(argv[++i]);
    } else if (std::strcmp(argv[i], "--sequential") == 0 && i + 1 < argc) {
      sequential = std::stoi(argv[++i]);
    } else if (std::strcmp(argv[i], "--common") == 0 && i + 1 < argc) {
      backbone_options.min_common_neighbours = std::stoi(argv[++i]);
    } else if (std::strcmp(argv[i], "--new-pairs") == 0 && i + 1 < argc) {
      backbone_options.max_new_pairs_per_image = std::stoi(argv[++i]);
    } else if (std::strcmp(argv[i], "--pnp-ratio") == 0 && i + 1 < argc) {
      backbone_options.mapper.min_pnp_inlier_ratio = std::stod(argv[++i]);
    } else if (std::strcmp(argv[i], "--ransac-px") == 0 && i + 1 < argc) {
      backbone_options.mapper.ransac_error_px = std::stod(argv[++i]);
    } else if (std::strcmp(argv[i], "--min-angle") == 0 && i + 1 < argc) {
      backbone_options.mapper.min_triangulation_angle_deg = std::stod(argv[++i]);
    } else if (std::strcmp(argv[i], "--no-k1") == 0) {
      backbone_options.mapper.bundle_adjustment.refine_distortion = false;
    } else if (std::strcmp(argv[i], "--no-new-pairs") == 0) {
      backbone_options.verify_new_pairs = false;
    } else if (std::strcmp(argv[i], "--work") == 0 && i + 1 < argc) {
      work = argv[++i];
    } else if (std::strcmp(argv[i], "--local-images") == 0 && i + 1 < argc) {
      backbone_options.mapper.local_ba_images = std::stoi(argv[++i]);
    } else if (std::strcmp(argv[i], "--local-iterations") == 0 && i + 1 < argc) {
      backbone_options.mapper.local_ba_iterations = std::stoi(argv[++i]);
    } else if (std::strcmp(argv[i], "--growth") == 0 && i + 1 < argc) {
      backbone_options.mapper.global_ba_growth = std::stod(argv[++i]);
    } else if (std::strcmp(argv[i], "--global-iterations") == 0 && i + 1 < argc) {
      backbone_options.mapper.global_ba_iterations = std::stoi(argv[++i]);
    } else if (std::strcmp(argv[i], "--debug") == 0) {
      SetLogLevel(LogLevel::kDebug);
    }
  }
  const ImageCollection images = ImageCollection::FromDataset(dataset);
  const SiftMatcher matcher(sift);
  const FeatureStore store(work / "features", matcher);  // kept between runs: features are reused
  const auto graph_start = std::chrono::steady_clock::now();
  const VladRetriever vlad(store);
  const GpsRetriever gps;
  const Retriever* retriever = retrieval == "gps" ? static_cast<const Retriever*>(&gps) : &vlad;
  // The graph is cached beside the features (a rerun with other backbone options reuses it).
  const fs::path graph_folder = work / ("graph-" + retrieval);
  GraphBuildResult graph;
  if (fs::exists(graph_folder / "matches.g3m")) {
    graph = LoadGraphBuildResult(graph_folder);
  } else {
    graph = BuildProximityGraph(images, store, matcher, retriever);
    SaveGraphBuildResult(graph, graph_folder);
  }
  const double graph_seconds = Since(graph_start);
  SequentialChunkerOptions sequential_options;
  sequential_options.chunk_size = sequential;
  const ChunkPlan plan =
      sequential > 0 ? SequentialChunks(images.NumImages(), sequential_options) : Chunker().Plan(graph.graph);
  std::printf("%s: %zu images, %zu edges, %zu components, %zu chunks; graph %.1f s (features %.1f s)\n",
              dataset.c_str(), images.NumImages(), graph.graph.NumEdges(), graph.stats.components,
              plan.chunks.size(), graph_seconds, graph.stats.feature_seconds);

  std::unique_ptr<SyntheticSurvey> survey;
  std::vector<RegisteredImage> truth;
  if (!preset.empty()) {
    survey = std::make_unique<SyntheticSurvey>(SyntheticSurvey::Make(SurveyOptions::Preset(preset, seed)));
    truth = survey->GroundTruth(images);
  }

  ClassicalBackbone backbone(store, matcher, graph, backbone_options);
  std::printf("%5s %6s %10s %8s %7s %8s %9s %9s %8s %8s %8s\n", "chunk", "images", "registered", "seconds",
              "new/try", "points", "reproj_px", "focal_px", "rot_deg", "rot_max", "ate_rel");
  double total_seconds = 0;
  size_t total_images = 0, total_registered = 0, failures = 0, done = 0;
  for (const Chunk& chunk : plan.chunks) {
    if (done++ >= max_chunks) break;
    ChunkPrediction prediction;
    try {
      prediction = backbone.Predict(images, chunk);
    } catch (const std::exception& error) {
      ++failures;
      std::printf("%5u %6zu FAILED: %s\n", chunk.chunk_id, chunk.members.size(), error.what());
      continue;
    }
    const ClassicalChunkReport& report = backbone.last_report();
    total_seconds += report.seconds_total;
    total_images += report.images;
    total_registered += report.registered;
    std::string rotation = "-", rotation_max = "-", ate = "-";
    if (!truth.empty()) {
      // Align the chunk's registered cameras to ground truth and compare rotations.
      Reconstruction estimate;
      for (const ImagePrediction& image : prediction.images) {
        if (!image.registered) continue;
        RegisteredImage registered;
        registered.image_id = image.image_id;
        registered.cam_from_world = image.cam_from_chunk;
        estimate.images.push_back(registered);
      }
      estimate.components.push_back({chunk.chunk_id, {chunk.chunk_id}, estimate.images.size()});
      const PoseEvaluation evaluation = EvaluatePoses(estimate, truth);
      // Relative ATE: RMSE over the spread of the true centres of the chunk.
      Points3d centres(estimate.images.size(), 3);
      for (size_t k = 0; k < estimate.images.size(); ++k) {
        centres.row(k) = truth[estimate.images[k].image_id].ProjectionCenter().transpose();
      }
      const double extent = (centres.rowwise() - centres.colwise().mean()).rowwise().norm().maxCoeff();
      // Images placed far off (after the chunk's alignment), for diagnosis.
      if (!evaluation.component_alignments.empty()) {
        const Sim3d& align = evaluation.component_alignments.front().second;
        for (const RegisteredImage& image : estimate.images) {
          const Eigen::Quaterniond aligned = image.cam_from_world.rotation * align.rotation.inverse();
          const double error = aligned.angularDistance(truth[image.image_id].cam_from_world.rotation) * 180 / M_PI;
          if (error > 2.0) {
            const auto local = std::find(chunk.members.begin(), chunk.members.end(), image.image_id) - chunk.members.begin();
            std::printf("      image %u (%s, chunk index %zd) off by %.1f deg, %zu samples\n", image.image_id,
                        images.Image(image.image_id).name.c_str(), local, error,
                        prediction.FindImage(image.image_id)->keypoints.size());
          }
        }
      }
      rotation = fmt::format("{:.3f}", evaluation.rotation_error_mean_deg);
      rotation_max = fmt::format("{:.3f}", evaluation.rotation_error_max_deg);
      ate = fmt::format("{:.4f}", extent > 0 ? evaluation.ate_rmse / extent : 0.0);
    }
    std::printf("%5u %6zu %10zu %8.2f %3zu/%-3zu %8zu %9.3f %9.1f %8s %8s %8s\n", chunk.chunk_id, report.images,
                report.registered, report.seconds_total, report.new_pairs_verified, report.new_pairs_tried,
                report.points, report.mean_reprojection_error_px,
                report.cameras.empty() ? 0.0 : report.cameras.front().fx, rotation.c_str(), rotation_max.c_str(),
                ate.c_str());
    if (!report.cameras.empty()) std::printf("      camera 0: f %.1f, k1 %.5f\n", report.cameras[0].fx, report.cameras[0].k1);
    std::printf("      time: features %.2f s, new pairs %.2f s, mapping %.2f s; %zu tracks, %zu observations\n",
                report.seconds_features, report.seconds_verification, report.seconds_mapping, report.tracks,
                report.observations);
    std::fflush(stdout);
  }
  std::printf("total: %zu/%zu registered (%.1f%%), %zu failed chunks, %.1f s in chunks (%.2f s per image)\n",
              total_registered, total_images, total_images ? 100.0 * total_registered / total_images : 0.0,
              failures, total_seconds, total_images ? total_seconds / total_images : 0.0);
  return 0;
}
