// Proximity-graph benchmark: pairs proposed / verified per kind, verification throughput,
// feature extraction time per image, and (on synthetic surveys) recall / precision against
// ground-truth co-visibility.
//   g3ar_bench_graph DATASET [--synthetic PRESET SEED] [--retrieval vlad|gps] [--preset paper|wide]
//                    [--pipeline-preset fast|paper|wide-retrieval] (its graph and feature options)
//                    [--no-standardize] [--tau T] [--guided] [--window W] [--quantile Q]
//                    [--ratio R] [--guided-ratio R] [--contrast C] [--features N] [--size PX]
//                    [--predicted | --no-predicted] [--min-overlap O] [--per-image N] [--rounds R]
//                    [--propagation | --no-propagation] [--keep K] [--temporal W] [--work DIR]
//                    [--graph FOLDER] (judge a built graph, e.g. a workspace's graph/: no inlier precision)
// DATASET is a folder with images/ (+ metadata.csv). With --synthetic the ground truth of that
// preset and seed (as written by `g3ar synth`) gives recall (pairs with >= 30% footprint overlap
// both ways that are edges) and precision (edges whose views overlap at all).
#include <chrono>
#include <cstdio>
#include <cstring>
#include <string>
#include <unordered_map>
#include <algorithm>

#include "g3ar/features/sift_matcher.h"
#include "g3ar/graph/graph_builder.h"
#include "g3ar/pipeline/pipeline_options.h"
#include "g3ar/synth/covisibility.h"

using namespace g3ar;
namespace fs = std::filesystem;

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr,
                 "usage: g3ar_bench_graph DATASET [--synthetic PRESET SEED] [--retrieval vlad|gps] "
                 "[--preset paper|wide] [--pipeline-preset NAME] [--no-standardize] [--tau T] [--guided] [--window W] [--quantile Q] "
                 "[--ratio R] [--guided-ratio R] "
                 "[--contrast C] [--features N] [--size PX] [--predicted | --no-predicted] [--min-overlap O] "
                 "[--per-image N] [--rounds R] [--propagation | --no-propagation] [--keep K] [--temporal W] "
                 "[--work DIR] [--graph FOLDER]\n");
    return 2;
  }
  const fs::path dataset = argv[1];
  std::string preset, retrieval = "vlad";
  uint64_t seed = 0;
  GraphBuilderOptions options;
  SiftMatcherOptions sift;
  VladOptions vlad_options;
  fs::path work = fs::temp_directory_path() / "g3ar_bench_graph";
  fs::path graph_folder;  // --graph: judge this built graph (a workspace's graph/ folder) instead
  for (int i = 2; i < argc; ++i) {
    if (std::strcmp(argv[i], "--synthetic") == 0 && i + 2 < argc) {
      preset = argv[++i];
      seed = std::stoull(argv[++i]);
    } else if (std::strcmp(argv[i], "--retrieval") == 0 && i + 1 < argc) {
      retrieval = argv[++i];
    } else if (std::strcmp(argv[i], "--preset") == 0 && i + 1 < argc) {
      options = GraphBuilderOptions::Preset(argv[++i]);
    } else if (std::strcmp(argv[i], "--pipeline-preset") == 0 && i + 1 < argc) {
      const PipelineOptions pipeline = PipelineOptions::Preset(argv[++i]);
      options = pipeline.graph;
      sift = pipeline.features;
    } else if (std::strcmp(argv[i], "--guided") == 0) {
      options.verification.guided_matching = true;
    } else if (std::strcmp(argv[i], "--window") == 0 && i + 1 < argc) {
      options.verification.guided_window = std::stod(argv[++i]);
    } else if (std::strcmp(argv[i], "--no-standardize") == 0) {
      vlad_options.standardize_per_flight = false;
    } else if (std::strcmp(argv[i], "--tau") == 0 && i + 1 < argc) {
      options.verification.min_weight = std::stod(argv[++i]);
    } else if (std::strcmp(argv[i], "--quantile") == 0 && i + 1 < argc) {
      options.verification.guided_distance_quantile = std::stod(argv[++i]);
    } else if (std::strcmp(argv[i], "--ratio") == 0 && i + 1 < argc) {
      sift.ratio = std::stod(argv[++i]);
    } else if (std::strcmp(argv[i], "--guided-ratio") == 0 && i + 1 < argc) {
      sift.guided_ratio = std::stod(argv[++i]);
    } else if (std::strcmp(argv[i], "--contrast") == 0 && i + 1 < argc) {
      sift.contrast_threshold = std::stod(argv[++i]);
    } else if (std::strcmp(argv[i], "--features") == 0 && i + 1 < argc) {
      sift.max_features = std::stoi(argv[++i]);
    } else if (std::strcmp(argv[i], "--size") == 0 && i + 1 < argc) {
      sift.max_image_size = std::stoi(argv[++i]);
    } else if (std::strcmp(argv[i], "--predicted") == 0) {
      options.predicted.enabled = true;
    } else if (std::strcmp(argv[i], "--no-predicted") == 0) {
      options.predicted.enabled = false;
    } else if (std::strcmp(argv[i], "--min-overlap") == 0 && i + 1 < argc) {
      options.predicted.min_overlap = std::stod(argv[++i]);
    } else if (std::strcmp(argv[i], "--per-image") == 0 && i + 1 < argc) {
      options.predicted.max_per_image = std::stoi(argv[++i]);
    } else if (std::strcmp(argv[i], "--rounds") == 0 && i + 1 < argc) {
      options.predicted.max_rounds = std::stoi(argv[++i]);
    } else if (std::strcmp(argv[i], "--propagation") == 0) {
      options.propagation = true;
    } else if (std::strcmp(argv[i], "--no-propagation") == 0) {
      options.propagation = false;
    } else if (std::strcmp(argv[i], "--keep") == 0 && i + 1 < argc) {
      options.retrieval.keep = std::stoi(argv[++i]);
    } else if (std::strcmp(argv[i], "--temporal") == 0 && i + 1 < argc) {
      options.temporal_window = std::stoi(argv[++i]);
    } else if (std::strcmp(argv[i], "--graph") == 0 && i + 1 < argc) {
      graph_folder = argv[++i];
    } else if (std::strcmp(argv[i], "--work") == 0 && i + 1 < argc) {
      work = argv[++i];
    }
  }
  if (graph_folder.empty()) fs::remove_all(work);
  const auto start = std::chrono::steady_clock::now();
  const ImageCollection images = ImageCollection::FromDataset(dataset);
  const SiftMatcher matcher(sift);
  const FeatureStore store(work / "features", matcher);
  const VladRetriever vlad(store, vlad_options);
  const GpsRetriever gps;
  const Retriever* retriever = retrieval == "gps" ? static_cast<const Retriever*>(&gps) : &vlad;
  const GraphBuildResult result = graph_folder.empty()
                                      ? BuildProximityGraph(images, store, matcher, retriever, options)
                                      : LoadGraphBuildResult(graph_folder);
  if (result.graph.NumImages() != images.NumImages()) {
    std::fprintf(stderr, "%s holds a graph of %zu images, the dataset %zu\n", graph_folder.c_str(),
                 result.graph.NumImages(), images.NumImages());
    return 1;
  }
  const double total = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const GraphStats& s = result.stats;
  std::printf("%s: %zu images, %zu edges, %zu components, end to end %.1f s\n", dataset.c_str(),
              images.NumImages(), result.graph.NumEdges(), s.components, total);
  std::printf("  features: %.1f s (%.3f s per image, 2 threads)\n", s.feature_seconds, s.feature_seconds / images.NumImages());
  std::printf("  proposed: temporal %zu, retrieval %zu, propagation %zu\n", s.proposed[0], s.proposed[1], s.proposed[2]);
  std::printf("  verified: temporal %zu, retrieval %zu, propagation %zu (%zu pairs in %.1f s, %.1f pairs/s)\n",
              s.verified[0], s.verified[1], s.verified[2], s.pairs_tried, s.verification_seconds,
              s.pairs_tried / std::max(1e-9, s.verification_seconds));
  if (preset.empty()) return 0;

  const SyntheticSurvey survey = SyntheticSurvey::Make(SurveyOptions::Preset(preset, seed));
  const size_t n = images.NumImages();
  std::vector<std::string> names;
  for (image_t i = 0; i < n; ++i) names.push_back(images.Image(i).name);
  const CoVisibility covisibility = CoVisibility::ForImages(survey, names);
  const auto overlap = [&](image_t i, image_t j) { return covisibility.Overlap(i, j); };
  std::unordered_map<uint64_t, const PairAttempt*> attempted;
  for (const PairAttempt& a : result.attempts) attempted[PairKey(a.image_id1, a.image_id2)] = &a;
  size_t positives = 0, found = 0, edges = 0, false_edges = 0, missed_untried = 0;
  std::vector<double> missed_weights;
  for (image_t i = 0; i < n; ++i) {
    for (image_t j = i + 1; j < n; ++j) {
      const double a = overlap(i, j), b = overlap(j, i);
      const bool edge = result.graph.FindEdge(i, j).has_value();
      if (std::min(a, b) >= 0.3) {
        ++positives;
        found += edge;
        if (!edge) {
          const auto it = attempted.find(PairKey(i, j));
          if (it == attempted.end()) {
            ++missed_untried;
            if (std::getenv("G3AR_BENCH_VERBOSE") != nullptr) {
              std::printf("    never proposed: %s - %s (overlap %.2f / %.2f)\n", images.Image(i).name.c_str(),
                          images.Image(j).name.c_str(), a, b);
            }
          } else {
            missed_weights.push_back(it->second->weight);
            if (std::getenv("G3AR_BENCH_VERBOSE") != nullptr) {
              std::printf("    below tau: %s - %s (overlap %.2f / %.2f, w %.1f)\n", images.Image(i).name.c_str(),
                          images.Image(j).name.c_str(), a, b, it->second->weight);
            }
          }
        }
      }
      if (edge) {
        ++edges;
        false_edges += std::max(a, b) == 0.0;
      }
    }
  }
  std::printf("  ground truth: recall %.3f of %zu pairs with >= 30%% overlap; %zu of %zu edges (%.2f%%) join views "
              "without overlap\n",
              positives ? static_cast<double>(found) / positives : 0.0, positives, false_edges, edges,
              edges ? 100.0 * false_edges / edges : 0.0);
  // Inlier precision on a sample of edges: inliers whose keypoint in the first view, lifted with
  // the rendered depth and moved by the true relative pose, lands within 4 px of its partner.
  size_t inliers_checked = 0, inliers_consistent = 0, edges_sampled = 0;
  const size_t every = std::max<size_t>(1, result.graph.NumEdges() / 150);
  RenderOptions depth_only;
  depth_only.render_color = false;
  const Camera& camera = survey.camera();
  for (size_t e = 0; graph_folder.empty() && e < result.graph.NumEdges(); e += every) {
    const ProximityEdge& edge = result.graph.edges()[e];
    const image_t a = std::min(edge.image_id1, edge.image_id2), b = std::max(edge.image_id1, edge.image_id2);
    const Rigid3d& a_from_world = survey.images()[*survey.FindImage(images.Image(a).name)].cam_from_world;
    const Rigid3d& b_from_world = survey.images()[*survey.FindImage(images.Image(b).name)].cam_from_world;
    const RenderedView view = RenderView(survey.scene(), camera, a_from_world, depth_only);
    const ImageFeatures fa = store.Get(images, a), fb = store.Get(images, b);
    const Rigid3d b_from_a = b_from_world * a_from_world.Inverse();
    ++edges_sampled;
    for (const auto& [i, j] : result.inlier_matches.at(PairKey(a, b))) {
      const Eigen::Vector2d p(fa.keypoints(i, 0), fa.keypoints(i, 1));
      const float z = view.depth(static_cast<int>(std::lround(p.y())), static_cast<int>(std::lround(p.x())));
      if (z <= 0) continue;
      const Eigen::Vector3d in_a(z * (p.x() - camera.cx) / camera.fx, z * (p.y() - camera.cy) / camera.fy, z);
      ++inliers_checked;
      inliers_consistent +=
          (camera.ImgFromCam(b_from_a * in_a) - Eigen::Vector2d(fb.keypoints(j, 0), fb.keypoints(j, 1))).norm() < 4.0;
    }
  }
  std::printf("  inlier precision: %.3f of %zu inliers on %zu edges within 4 px of the true correspondence\n",
              inliers_checked ? static_cast<double>(inliers_consistent) / inliers_checked : 0.0, inliers_checked,
              edges_sampled);
  // w of the verified pairs by true overlap (min of both ways): where tau separates them.
  const double bins[] = {0.0, 1e-9, 0.1, 0.3, 0.5, 1.01};
  const char* labels[] = {"none", "(0, 0.1)", "[0.1, 0.3)", "[0.3, 0.5)", ">= 0.5"};
  std::vector<std::vector<double>> by_bin(5);
  for (const PairAttempt& attempt : result.attempts) {
    const double o = std::min(overlap(attempt.image_id1, attempt.image_id2), overlap(attempt.image_id2, attempt.image_id1));
    for (int b = 0; b < 5; ++b) {
      if (o >= bins[b] && o < bins[b + 1]) by_bin[b].push_back(attempt.weight);
    }
  }
  std::printf("  w of the pairs tried, by true overlap: quantiles 5%% / 50%% / 95%% / max\n");
  for (int b = 0; b < 5; ++b) {
    std::vector<double>& w = by_bin[b];
    if (w.empty()) continue;
    std::sort(w.begin(), w.end());
    const auto q = [&](double f) { return w[static_cast<size_t>(f * (w.size() - 1))]; };
    std::printf("    overlap %-10s %5zu pairs: %7.1f %7.1f %7.1f %7.1f\n", labels[b], w.size(), q(0.05), q(0.5), q(0.95),
                w.back());
  }
  std::sort(missed_weights.begin(), missed_weights.end());
  std::printf("  missed pairs: %zu never proposed, %zu verified below tau (median w %.0f)\n", missed_untried,
              missed_weights.size(), missed_weights.empty() ? 0.0 : missed_weights[missed_weights.size() / 2]);
  return 0;
}
