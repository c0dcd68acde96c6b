// Verification with guided matching on rendered views of the tiny survey.
#include <set>

#include <catch2/catch.hpp>

#include "g3ar/features/sift_matcher.h"
#include "g3ar/graph/verification.h"
#include "g3ar/synth/covisibility.h"
#include "test_utils.h"

using namespace g3ar;
namespace fs = std::filesystem;

TEST_CASE("guided matching adds correct matches to a verified pair and leaves unrelated views alone") {
  const fs::path dir = testing::FreshTempDir("guided");
  const SyntheticSurvey survey = SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 1));
  std::vector<std::string> names;
  for (const SurveyImage& image : survey.images()) names.push_back(image.name);
  const CoVisibility covisibility = CoVisibility::ForImages(survey, names);
  // View 10 with a partly overlapping view of its flight, and with one that sees none of it.
  size_t partner = 0, stranger = 0;
  for (size_t j = 0; j < names.size(); ++j) {
    const double o = std::min(covisibility.Overlap(10, j), covisibility.Overlap(j, 10));
    if (partner == 0 && j != 10 && o >= 0.3 && o <= 0.45) partner = j;
    if (stranger == 0 && std::max(covisibility.Overlap(10, j), covisibility.Overlap(j, 10)) == 0.0) stranger = j;
  }
  REQUIRE(partner > 0);
  REQUIRE(stranger > 0);
  const SiftMatcher matcher;
  const auto features = [&](size_t k) {
    const fs::path path = dir / (std::to_string(k) + ".jpg");
    WriteImage(survey.Render(k), path);
    return matcher.Extract(path);
  };
  const ImageFeatures a = features(10), b = features(partner), c = features(stranger);
  VerificationOptions options;
  options.guided_matching = true;
  options.guided_window = 0;  // the epipolar constraint and the descriptor limit only
  VerificationOptions unguided_options = options;
  unguided_options.guided_matching = false;

  const VerificationResult unguided = VerifyPair(a, b, matcher, unguided_options);
  const VerificationResult guided = VerifyPair(a, b, matcher, options);
  CAPTURE(partner, unguided.num_inliers, unguided.weight, guided.num_inliers, guided.weight);
  REQUIRE_FALSE(unguided.guided);
  REQUIRE(guided.guided);
  REQUIRE(guided.num_inliers > unguided.num_inliers);
  REQUIRE(guided.weight >= unguided.weight);
  REQUIRE(guided.verified);
  // The first inliers are kept, and the added matches are one to one with them.
  std::set<uint32_t> left, right;
  for (const auto& [i, j] : guided.inliers) {
    REQUIRE(left.insert(i).second);
    REQUIRE(right.insert(j).second);
  }
  for (size_t k = 0; k < unguided.inliers.size(); ++k) REQUIRE(guided.inliers[k] == unguided.inliers[k]);
  REQUIRE(guided.inliers.size() == guided.num_inliers);
  // Every guided inlier satisfies F, and F is that of the true relative pose: the inliers'
  // keypoints agree with the rendered geometry.
  for (const auto& [i, j] : guided.inliers) {
    REQUIRE(SampsonError(guided.F, a.keypoints.row(i).transpose().cast<double>(),
                         b.keypoints.row(j).transpose().cast<double>()) <= options.max_epipolar_error + 1e-6);
  }
  const RenderedView depth = survey.Render(10);
  const Camera& camera = survey.camera();
  const Rigid3d b_from_a = survey.images()[partner].cam_from_world * survey.images()[10].cam_from_world.Inverse();
  int checked = 0, consistent = 0;
  for (const auto& [i, j] : guided.inliers) {
    const Eigen::Vector2d p(a.keypoints(i, 0), a.keypoints(i, 1));
    const float z = depth.depth(static_cast<int>(std::lround(p.y())), static_cast<int>(std::lround(p.x())));
    if (z <= 0) continue;
    const Eigen::Vector3d in_a(z * (p.x() - camera.cx) / camera.fx, z * (p.y() - camera.cy) / camera.fy, z);
    const Eigen::Vector2d predicted = camera.ImgFromCam(b_from_a * in_a);
    ++checked;
    consistent += (predicted - Eigen::Vector2d(b.keypoints(j, 0), b.keypoints(j, 1))).norm() < 4.0;
  }
  REQUIRE(checked > 100);
  REQUIRE(consistent > 0.97 * checked);

  // Unrelated views: no convincing first estimate, so no guided matching and no edge.
  const VerificationResult none = VerifyPair(a, c, matcher, options);
  CAPTURE(stranger, none.num_matches, none.num_inliers, none.weight);
  REQUIRE_FALSE(none.guided);
  REQUIRE_FALSE(none.verified);
  REQUIRE(none.weight < 20);
}
