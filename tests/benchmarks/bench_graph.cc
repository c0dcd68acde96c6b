// Proximity-graph benchmark: pairs proposed / verified per kind, verification throughput,
// feature extraction time per image, and (on synthetic surveys) recall / precision against
// ground-truth co-visibility.
//   g3ar_bench_graph DATASET [--synthetic PRESET SEED] [--retrieval vlad|gps] [--work DIR]
// DATASET is a folder with images/ (+ metadata.csv). With --synthetic the ground truth of that
// preset and seed (as written by `g3ar synth`) gives recall (pairs with >= 30% footprint overlap
// both ways that are edges) and precision (edges whose views overlap at all).
#include <chrono>
#include <cstdio>
#include <cstring>
#include <string>

#include "g3ar/graph/graph_builder.h"
#include "g3ar/synth/survey.h"

using namespace g3ar;
namespace fs = std::filesystem;

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: g3ar_bench_graph DATASET [--synthetic PRESET SEED] [--retrieval vlad|gps] [--work DIR]\n");
    return 2;
  }
  const fs::path dataset = argv[1];
  std::string preset, retrieval = "vlad";
  uint64_t seed = 0;
  fs::path work = fs::temp_directory_path() / "g3ar_bench_graph";
  for (int i = 2; i < argc; ++i) {
    if (std::strcmp(argv[i], "--synthetic") == 0 && i + 2 < argc) {
      preset = argv[++i];
      seed = std::stoull(argv[++i]);
    } else if (std::strcmp(argv[i], "--retrieval") == 0 && i + 1 < argc) {
      retrieval = argv[++i];
    } else if (std::strcmp(argv[i], "--work") == 0 && i + 1 < argc) {
      work = argv[++i];
    }
  }
  fs::remove_all(work);
  const auto start = std::chrono::steady_clock::now();
  const ImageCollection images = ImageCollection::FromDataset(dataset);
  const SiftMatcher matcher;
  const FeatureStore store(work / "features", matcher);
  const VladRetriever vlad(store);
  const GpsRetriever gps;
  const Retriever* retriever = retrieval == "gps" ? static_cast<const Retriever*>(&gps) : &vlad;
  const GraphBuildResult result = BuildProximityGraph(images, store, matcher, retriever);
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
  RenderOptions depth_only;
  depth_only.render_color = false;
  const Camera small = survey.camera().Rescaled(0.125, 0.125, survey.camera().width / 8, survey.camera().height / 8);
  std::vector<Rigid3d> poses(n);
  std::vector<RenderedView> depth(n);
  for (image_t i = 0; i < n; ++i) {
    poses[i] = survey.images()[*survey.FindImage(images.Image(i).name)].cam_from_world;
    depth[i] = RenderView(survey.scene(), small, poses[i], depth_only);
  }
  const auto overlap = [&](image_t i, image_t j) {
    int seen = 0, total_pixels = 0;
    const Rigid3d world_from_i = poses[i].Inverse();
    for (int v = 0; v < small.height; v += 2) {
      for (int u = 0; u < small.width; u += 2) {
        const float z = depth[i].depth(v, u);
        if (z <= 0) continue;
        ++total_pixels;
        const Eigen::Vector3d in_j = poses[j] * (world_from_i * Eigen::Vector3d(z * (u - small.cx) / small.fx,
                                                                                z * (v - small.cy) / small.fy, z));
        if (in_j.z() <= 0) continue;
        const Eigen::Vector2d p = small.ImgFromCam(in_j);
        const int pu = static_cast<int>(std::lround(p.x())), pv = static_cast<int>(std::lround(p.y()));
        if (pu < 0 || pv < 0 || pu >= small.width || pv >= small.height) continue;
        seen += std::abs(depth[j].depth(pv, pu) - in_j.z()) < 0.03 * in_j.z();
      }
    }
    return total_pixels > 0 ? static_cast<double>(seen) / total_pixels : 0.0;
  };
  size_t positives = 0, found = 0, edges = 0, false_edges = 0;
  for (image_t i = 0; i < n; ++i) {
    for (image_t j = i + 1; j < n; ++j) {
      const double a = overlap(i, j), b = overlap(j, i);
      const bool edge = result.graph.FindEdge(i, j).has_value();
      if (std::min(a, b) >= 0.3) {
        ++positives;
        found += edge;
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
  return 0;
}
