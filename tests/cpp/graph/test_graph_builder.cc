#include <fstream>
#include <set>

#include <catch2/catch.hpp>

#include "g3ar/features/sift_matcher.h"
#include "g3ar/graph/graph_builder.h"
#include "g3ar/synth/covisibility.h"
#include "test_utils.h"

using namespace g3ar;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

namespace {

// Features whose keypoints sit in the centres of the first `cells` cells of a 10 x 10 grid
// over a 100 x 100 image (one keypoint per cell).
ImageFeatures GridFeatures(int cells) {
  ImageFeatures f;
  f.width = f.height = 100;
  f.keypoints.resize(cells, 2);
  for (int c = 0; c < cells; ++c) f.keypoints.row(c) << (c % 10) * 10 + 5, (c / 10) * 10 + 5;
  f.scales = Eigen::VectorXf::Ones(cells);
  f.descriptors = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>::Zero(cells, 4);
  return f;
}

std::vector<std::pair<uint32_t, uint32_t>> Inliers(int count, int cells1, int cells2) {
  std::vector<std::pair<uint32_t, uint32_t>> inliers;
  for (int k = 0; k < count; ++k) inliers.emplace_back(k % cells1, k % cells2);
  return inliers;
}

}  // namespace

TEST_CASE("w_ij = |M| x max(rho_i, rho_j) on constructed inliers, kept at tau = 200") {
  const ImageFeatures a = GridFeatures(25), b = GridFeatures(40);
  const VerificationOptions options;  // tau 200, 10 x 10 grid
  const VerificationResult weak = WeighInliers(a, b, Inliers(300, 25, 40), 400, options);
  REQUIRE(weak.coverage1 == 0.25);
  REQUIRE(weak.coverage2 == 0.40);
  REQUIRE(weak.weight == 300 * 0.40);
  REQUIRE_FALSE(weak.verified);
  const VerificationResult strong = WeighInliers(a, b, Inliers(500, 25, 40), 600, options);
  REQUIRE(strong.weight == 200.0);  // exactly tau: kept
  REQUIRE(strong.verified);
  REQUIRE(strong.num_inliers == 500);
  REQUIRE(strong.num_matches == 600);
  REQUIRE(strong.inliers.size() == 500);
  REQUIRE(GridCoverage({{0, 0}, {99, 99}, {99.4f, 0}}, 100, 100, 10) == Approx(0.03));
  REQUIRE_THROWS_WITH(WeighInliers(a, b, {{25, 0}}, 1, options), Contains("outside the keypoints"));
  // Too few tentative matches: not verified, nothing fitted.
  const VerificationResult none = VerifyPair(a, b, {{0, 0, 0.1f}, {1, 1, 0.1f}}, options);
  REQUIRE_FALSE(none.verified);
  REQUIRE(none.weight == 0);
}

TEST_CASE("propagation proposes exactly the expected pairs on a hand-built G0") {
  ProximityGraph g0(6);
  g0.AddEdge({0, 1, EdgeKind::kRetrieval, 400, 0.8, 320});
  g0.AddEdge({1, 2, EdgeKind::kTemporal, 400, 0.8, 320});
  g0.AddEdge({1, 3, EdgeKind::kTemporal, 400, 0.8, 320});
  g0.AddEdge({0, 2, EdgeKind::kTemporal, 400, 0.8, 320});
  g0.AddEdge({3, 4, EdgeKind::kTemporal, 400, 0.8, 320});
  g0.AddEdge({4, 5, EdgeKind::kRetrieval, 400, 0.8, 320});
  // 0 -> 1 proposes 0 with 1's neighbours {2, 3}: 2 is linked to 0 already, so (0, 3).
  // 1 -> 0 proposes 1 with 0's neighbours {2}: linked. 4 <-> 5: 5 with 3, and 4 with none.
  const auto pairs = PropagationCandidates(g0, {{0, 1}, {4, 5}}, {{3, 5}});
  REQUIRE(pairs.empty() == false);
  std::set<std::pair<image_t, image_t>> got;
  for (const CandidatePair& p : pairs) {
    REQUIRE(p.kind == EdgeKind::kPropagation);
    got.emplace(p.image_id1, p.image_id2);
  }
  // (3, 5) was tried already, so only (0, 3) remains.
  REQUIRE(got == std::set<std::pair<image_t, image_t>>{{0, 3}});
  REQUIRE(PropagationCandidates(g0, {{4, 5}}, {}).size() == 1);  // (3, 5)
}

TEST_CASE("temporal candidates: +-window frames within a flight, none where order is unknown") {
  std::vector<ImageInfo> infos;
  for (int k = 0; k < 5; ++k) {
    ImageInfo info;
    info.name = "a/" + std::to_string(k);
    info.sequence_id = 0;
    info.frame = k * (k == 4 ? 3 : 1);  // frames 0 1 2 3 12
    infos.push_back(info);
  }
  for (int k = 0; k < 3; ++k) {
    ImageInfo info;
    info.name = "b/" + std::to_string(k);
    info.sequence_id = 1;
    info.frame = k;
    info.has_frame = false;
    infos.push_back(info);
  }
  const ImageCollection images = ImageCollection::FromImages(infos, {"a", "b"});
  const auto pairs = TemporalCandidates(images, 2);
  std::set<std::pair<image_t, image_t>> got;
  for (const CandidatePair& p : pairs) got.emplace(p.image_id1, p.image_id2);
  REQUIRE(got == std::set<std::pair<image_t, image_t>>{{0, 1}, {0, 2}, {1, 2}, {1, 3}, {2, 3}});
}

// Issue 4's target: recall >= 0.95 of the pairs with >= 30% footprint overlap both ways, and no
// edge between views that share nothing, with the paper's settings.
TEST_CASE("on the tiny survey the graph links the overlapping pairs and no blind one") {
  const fs::path root = testing::FreshTempDir("graph_tiny");
  const SyntheticSurvey survey = SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 1));
  DatasetWriteOptions write;
  write.point_spacing = 5.0;
  survey.WriteDataset(root / "ds", write);
  const ImageCollection images = ImageCollection::FromDataset(root / "ds");
  SiftMatcherOptions sift;
  sift.max_features = 2048;  // tau scales with it (SiftMatcher::CalibratedMinWeight); a quarter of the matching work
  const SiftMatcher matcher(sift);
  const FeatureStore store(root / "features", matcher);
  const VladRetriever retriever(store);
  const GraphBuildResult result = BuildProximityGraph(images, store, matcher, &retriever);
  const ProximityGraph& graph = result.graph;
  const size_t n = images.NumImages();
  std::vector<std::string> names;
  for (image_t i = 0; i < n; ++i) names.push_back(images.Image(i).name);
  const CoVisibility covisibility = CoVisibility::ForImages(survey, names);
  const auto overlap = [&](image_t i, image_t j) { return covisibility.Overlap(i, j); };
  int strong = 0, strong_found = 0, false_edges = 0;
  for (image_t i = 0; i < n; ++i) {
    for (image_t j = i + 1; j < n; ++j) {
      const double o = std::min(overlap(i, j), overlap(j, i));
      const bool edge = graph.FindEdge(i, j).has_value();
      if (o >= 0.3) {
        ++strong;
        strong_found += edge;
      }
      if (edge && std::max(overlap(i, j), overlap(j, i)) == 0.0) ++false_edges;
    }
  }
  CAPTURE(graph.NumEdges(), strong, strong_found, false_edges, result.stats.pairs_tried);
  REQUIRE(strong > 20);
  REQUIRE(strong_found >= 0.95 * strong);
  REQUIRE(result.stats.components == 1);
  REQUIRE(false_edges == 0);
  REQUIRE(result.stats.verified[static_cast<int>(EdgeKind::kTemporal)] > 0);
  REQUIRE(result.stats.verified[static_cast<int>(EdgeKind::kRetrieval)] > 0);
  REQUIRE(result.inlier_matches.size() == graph.NumEdges());
  // The weak pairs: verified below tau with >= 15 inliers, none an edge, each a tried pair.
  const GraphBuilderOptions defaults;
  for (const auto& [key, matches] : result.weak_matches) {
    const auto a = static_cast<image_t>(key >> 32), b = static_cast<image_t>(key & 0xffffffffu);
    CAPTURE(a, b);
    REQUIRE_FALSE(graph.FindEdge(a, b).has_value());
    REQUIRE(matches.size() >= static_cast<size_t>(defaults.min_weak_pair_inliers));
    const auto attempt = std::find_if(result.attempts.begin(), result.attempts.end(), [&](const PairAttempt& t) {
      return t.image_id1 == a && t.image_id2 == b;
    });
    REQUIRE(attempt != result.attempts.end());
    REQUIRE(attempt->num_inliers == matches.size());
  }
  size_t weak_attempts = 0;
  for (const PairAttempt& t : result.attempts) {
    weak_attempts += !graph.FindEdge(t.image_id1, t.image_id2) &&
                     t.num_inliers >= static_cast<uint32_t>(defaults.min_weak_pair_inliers);
  }
  REQUIRE(result.weak_matches.size() == weak_attempts);

  // With room for only one image's features in memory the graph is the same, pair for pair.
  GraphBuilderOptions small_cache;
  small_cache.feature_memory_mb = 1;
  const GraphBuildResult again = BuildProximityGraph(images, store, matcher, &retriever, small_cache);
  REQUIRE(again.attempts.size() == result.attempts.size());
  for (size_t k = 0; k < result.attempts.size(); ++k) {
    REQUIRE(again.attempts[k].image_id1 == result.attempts[k].image_id1);
    REQUIRE(again.attempts[k].image_id2 == result.attempts[k].image_id2);
    REQUIRE(again.attempts[k].num_inliers == result.attempts[k].num_inliers);
    REQUIRE(again.attempts[k].weight == result.attempts[k].weight);
  }
  REQUIRE(again.graph.NumEdges() == graph.NumEdges());
  REQUIRE(again.inlier_matches == result.inlier_matches);
  REQUIRE(again.weak_matches == result.weak_matches);
}
