// Predicted propagation (graph/graph_builder.h): the overlap a homography predicts, the homography
// fitted to a pair's inliers, and the pairs two edges apart that the composed homographies
// propose.
#include <set>

#include <catch2/catch.hpp>

#include "g3ar/features/sift_matcher.h"
#include "g3ar/graph/graph_builder.h"
#include "g3ar/synth/covisibility.h"
#include "test_utils.h"

using namespace g3ar;
namespace fs = std::filesystem;

namespace {

// Normalised-coordinate translation by (dx, dy).
Eigen::Matrix3d Shift(double dx, double dy) {
  Eigen::Matrix3d H = Eigen::Matrix3d::Identity();
  H(0, 2) = dx;
  H(1, 2) = dy;
  return H;
}

std::set<std::pair<image_t, image_t>> PairSet(const std::vector<CandidatePair>& pairs) {
  std::set<std::pair<image_t, image_t>> got;
  for (const CandidatePair& p : pairs) {
    REQUIRE(p.kind == EdgeKind::kPropagation);
    REQUIRE(p.image_id1 < p.image_id2);
    got.emplace(p.image_id1, p.image_id2);
  }
  return got;
}

}  // namespace

TEST_CASE("predicted overlap of a homography: identity, shifts, a zoom, degenerate ones") {
  REQUIRE(PredictedOverlap(Eigen::Matrix3d::Identity()) == 1.0);
  REQUIRE(PredictedOverlap(-2.0 * Eigen::Matrix3d::Identity()) == 1.0);  // scale and sign do not matter
  // Half the image shifted out each way (4 of 8 sample columns stay), both directions.
  REQUIRE(PredictedOverlap(Shift(0.5, 0)) == 0.5);
  REQUIRE(PredictedOverlap(Shift(0, -0.5)) == 0.5);
  REQUIRE(PredictedOverlap(Shift(0.5, 0.5)) == 0.25);
  REQUIRE(PredictedOverlap(Shift(1.5, 0)) == 0.0);
  // A 2x zoom: a quarter of the first image lands in the second, all of the second in the first;
  // the smaller fraction counts.
  Eigen::Matrix3d zoom = Eigen::Matrix3d::Identity();
  zoom(0, 0) = zoom(1, 1) = 2;
  REQUIRE(PredictedOverlap(zoom) == 0.25);
  REQUIRE(PredictedOverlap(zoom, 4) == 0.25);
  REQUIRE(PredictedOverlap(Eigen::Matrix3d::Zero()) == 0.0);
  Eigen::Matrix3d singular = Eigen::Matrix3d::Identity();
  singular(2, 2) = 0;
  singular(1, 1) = 0;
  REQUIRE(PredictedOverlap(singular) == 0.0);
  Eigen::Matrix3d nan = Eigen::Matrix3d::Identity();
  nan(0, 1) = std::nan("");
  REQUIRE(PredictedOverlap(nan) == 0.0);
  REQUIRE_THROWS_AS(PredictedOverlap(Eigen::Matrix3d::Identity(), 0), std::invalid_argument);
}

TEST_CASE("the overlap homography fitted to inliers is the true one, in normalised coordinates") {
  // A 400 x 300 first image and a 640 x 480 second; the truth maps normalised coordinates.
  Eigen::Matrix3d truth;
  truth << 0.9, 0.05, 0.2, -0.04, 1.1, -0.1, 0.05, -0.02, 1.0;
  ImageFeatures first, second;
  first.width = 400, first.height = 300;
  second.width = 640, second.height = 480;
  const int n = 60;
  first.keypoints.resize(n, 2);
  second.keypoints.resize(n, 2);
  std::vector<std::pair<uint32_t, uint32_t>> inliers;
  for (int k = 0; k < n; ++k) {
    const double u = 0.05 + 0.9 * ((k * 37) % 61) / 61.0, v = 0.05 + 0.9 * ((k * 17) % 59) / 59.0;
    const Eigen::Vector3d q = truth * Eigen::Vector3d(u, v, 1);
    first.keypoints.row(k) << static_cast<float>(u * first.width), static_cast<float>(v * first.height);
    second.keypoints.row(n - 1 - k) << static_cast<float>(q.x() / q.z() * second.width),
        static_cast<float>(q.y() / q.z() * second.height);
    inliers.emplace_back(k, n - 1 - k);
  }
  const Eigen::Matrix3d H = FitOverlapHomography(first, second, inliers);
  REQUIRE_FALSE(H.isZero());
  const Eigen::Matrix3d scaled = H / H(2, 2);
  CAPTURE(scaled);
  REQUIRE((scaled - truth).cwiseAbs().maxCoeff() < 1e-4);
  // Too few inliers or an unknown image size: none.
  REQUIRE(FitOverlapHomography(first, second, {inliers.begin(), inliers.begin() + 7}).isZero());
  ImageFeatures sizeless = first;
  sizeless.width = 0;
  REQUIRE(FitOverlapHomography(sizeless, second, inliers).isZero());
}

TEST_CASE("predicted propagation proposes exactly the pairs the composed homographies overlap") {
  // A strip of 5 images, each 0.3 of an image width east of the previous; edges only between
  // neighbours, each with the homography from the smaller id's coordinates to the larger's.
  ProximityGraph graph(6);
  std::unordered_map<uint64_t, Eigen::Matrix3d> homographies;
  for (image_t k = 0; k + 1 < 5; ++k) {
    graph.AddEdge({k, k + 1, EdgeKind::kTemporal, 100, 0.5, 50});
    homographies[PairKey(k, k + 1)] = Shift(-0.3, 0);
  }
  // Image 5 is linked to 2 without a homography (a matcher that verifies by other means).
  graph.AddEdge({2, 5, EdgeKind::kRetrieval, 100, 0.5, 50});
  PredictedPropagationOptions options;
  options.min_overlap = 0.3;
  // Two edges apart: a 0.6 shift leaves 3 of 8 sample columns (0.375); three apart is not composed.
  REQUIRE(PairSet(PredictedPropagationCandidates(graph, homographies, {}, options)) ==
          std::set<std::pair<image_t, image_t>>{{0, 2}, {1, 3}, {2, 4}});
  // A pair tried already is not proposed again; a higher threshold proposes none.
  REQUIRE(PairSet(PredictedPropagationCandidates(graph, homographies, {PairKey(1, 3)}, options)) ==
          std::set<std::pair<image_t, image_t>>{{0, 2}, {2, 4}});
  options.min_overlap = 0.4;
  REQUIRE(PredictedPropagationCandidates(graph, homographies, {}, options).empty());
  // (Composed in the wrong orientation, 1 -> 2 after 0 -> 1 would cancel out and every pair would
  // overlap fully.) Image 4 further east: (2, 4) is shifted by 0.9, 1 of 8 columns, not proposed.
  options.min_overlap = 0.3;
  homographies[PairKey(3, 4)] = Shift(-0.6, 0);
  REQUIRE(PairSet(PredictedPropagationCandidates(graph, homographies, {}, options)) ==
          std::set<std::pair<image_t, image_t>>{{0, 2}, {1, 3}});
  // Each image's best max_per_image: a star around 0 with neighbours shifted by 0.1 .. 0.5.
  ProximityGraph star(6);
  std::unordered_map<uint64_t, Eigen::Matrix3d> star_h;
  for (image_t k = 1; k <= 5; ++k) {
    star.AddEdge({0, k, EdgeKind::kRetrieval, 100, 0.5, 50});
    star_h[PairKey(0, k)] = Shift(0.1 * k, 0);  // 0 -> k
  }
  options.min_overlap = 0.25;  // pairs (a, b) of leaves overlap by 1 - 0.1 |a - b| sampled: >= 0.5
  REQUIRE(PredictedPropagationCandidates(star, star_h, {}, options).size() == 10);  // every pair of leaves
  options.max_per_image = 1;
  // Each leaf's best is a leaf next to it (0.875 sampled), ties to the smaller id: 1-2, 2-1, 3-2, 4-3, 5-4.
  REQUIRE(PairSet(PredictedPropagationCandidates(star, star_h, {}, options)) ==
          std::set<std::pair<image_t, image_t>>{{1, 2}, {2, 3}, {3, 4}, {4, 5}});
  options.max_per_image = 0;
  REQUIRE_THROWS_AS(PredictedPropagationCandidates(star, star_h, {}, options), std::invalid_argument);
}

TEST_CASE("predicted propagation on the tiny survey finds more true pairs than G0 and no blind one") {
  const fs::path root = testing::FreshTempDir("graph_predicted");
  const SyntheticSurvey survey = SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 1));
  DatasetWriteOptions write;
  write.point_spacing = 5.0;
  survey.WriteDataset(root / "ds", write);
  const ImageCollection images = ImageCollection::FromDataset(root / "ds");
  SiftMatcherOptions sift;
  sift.max_features = 1024;
  sift.first_octave = 0;
  const SiftMatcher matcher(sift);
  const FeatureStore store(root / "features", matcher);
  const VladRetriever retriever(store);
  GraphBuilderOptions options;
  options.retrieval = {30, 2, 1};  // few candidates, so most true pairs are left to propagation
  options.propagation = false;
  const GraphBuildResult g0 = BuildProximityGraph(images, store, matcher, &retriever, options);
  options.predicted.enabled = true;
  const GraphBuildResult predicted = BuildProximityGraph(images, store, matcher, &retriever, options);
  const size_t n = images.NumImages();
  std::vector<std::string> names;
  for (image_t i = 0; i < n; ++i) names.push_back(images.Image(i).name);
  const CoVisibility covisibility = CoVisibility::ForImages(survey, names);
  const auto count = [&](const GraphBuildResult& result, int* found, int* blind) {
    int strong = 0;
    *found = *blind = 0;
    for (image_t i = 0; i < n; ++i) {
      for (image_t j = i + 1; j < n; ++j) {
        const double a = covisibility.Overlap(i, j), b = covisibility.Overlap(j, i);
        const bool edge = result.graph.FindEdge(i, j).has_value();
        if (std::min(a, b) >= 0.3) {
          ++strong;
          *found += edge;
        }
        *blind += edge && std::max(a, b) == 0.0;
      }
    }
    return strong;
  };
  int found0 = 0, blind0 = 0, found = 0, blind = 0;
  const int strong = count(g0, &found0, &blind0);
  REQUIRE(count(predicted, &found, &blind) == strong);
  const size_t proposed = predicted.stats.proposed[static_cast<int>(EdgeKind::kPropagation)];
  CAPTURE(strong, found0, found, proposed, g0.stats.pairs_tried, predicted.stats.pairs_tried);
  REQUIRE(strong > 20);
  REQUIRE(blind == 0);
  REQUIRE(found >= found0 + 0.2 * strong);  // measured: 0.47 -> 0.95 of the strong pairs
  REQUIRE(found >= 0.9 * strong);
  // The prediction proposes mostly true neighbours: more than half of its pairs become edges.
  REQUIRE(predicted.stats.verified[static_cast<int>(EdgeKind::kPropagation)] > proposed / 2);
  // The first rounds are those of G0, pair for pair.
  REQUIRE(predicted.attempts.size() > g0.attempts.size());
  for (size_t k = 0; k < g0.attempts.size(); ++k) {
    REQUIRE(predicted.attempts[k].image_id1 == g0.attempts[k].image_id1);
    REQUIRE(predicted.attempts[k].image_id2 == g0.attempts[k].image_id2);
    REQUIRE(predicted.attempts[k].num_inliers == g0.attempts[k].num_inliers);
  }
}
