#include <algorithm>
#include <chrono>
#include <fstream>
#include <limits>
#include <numeric>
#include <optional>
#include <random>

#include <catch2/catch.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "g3ar/core/binary_io.h"
#include "g3ar/features/feature_store.h"
#include "g3ar/features/matcher.h"
#include "g3ar/features/sift_matcher.h"
#include "g3ar/synth/survey.h"
#include "test_utils.h"

using namespace g3ar;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

namespace {

using Descriptors = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// Counts extractions, delegating to SIFT.
class CountingMatcher : public Matcher {
 public:
  std::string Key() const override { return "counting-" + sift_.Key(); }
  ImageFeatures Extract(const fs::path& path) const override {
    ++calls;
    return sift_.Extract(path);
  }
  std::vector<FeatureMatch> Match(const ImageFeatures& a, const ImageFeatures& b) const override {
    return sift_.Match(a, b);
  }
  mutable int calls = 0;

 private:
  SiftMatcher sift_;
};

// Turns images as a learned matcher does (records each turn it is asked for), SIFT inside.
class TurningMatcher : public Matcher {
 public:
  std::string Key() const override { return "turning-" + sift_.Key(); }
  ImageFeatures Extract(const fs::path& path) const override {
    turns.push_back(std::nullopt);
    return sift_.Extract(path);
  }
  bool TurnsImages() const override { return true; }
  ImageFeatures ExtractTurned(const fs::path& path, double turn_deg) const override {
    turns.push_back(turn_deg);
    ImageFeatures features = sift_.Extract(path);
    features.turn_deg = turn_deg + misreport;
    return features;
  }
  std::vector<FeatureMatch> Match(const ImageFeatures& a, const ImageFeatures& b) const override {
    return sift_.Match(a, b);
  }
  mutable std::vector<std::optional<double>> turns;
  double misreport = 0;  // added to the turn it reports

 private:
  SiftMatcher sift_;
};

// A 640 m x 480 m image of Gaussian blobs (sigma pixels, drawn out to d^2 < reach2) on a 40 m grid
// jittered by +-5 m; *centres gets their centres (pixel (x, y) is centred at (x, y): the
// integer-centre convention).
cv::Mat RenderBlobs(int m, double sigma, double reach2, std::mt19937_64* rng, std::vector<Eigen::Vector2d>* centres) {
  std::uniform_real_distribution<double> jitter(-5.0 * m, 5.0 * m);
  for (int y = 30 * m; y < 460 * m; y += 40 * m) {
    for (int x = 30 * m; x < 620 * m; x += 40 * m) centres->push_back(Eigen::Vector2d(x, y) + testing::Draw2(jitter, *rng));
  }
  cv::Mat image(480 * m, 640 * m, CV_8U);
  for (int y = 0; y < image.rows; ++y) {
    for (int x = 0; x < image.cols; ++x) {
      double value = 20;
      for (const Eigen::Vector2d& c : *centres) {
        const double d2 = (Eigen::Vector2d(x, y) - c).squaredNorm();
        if (d2 < reach2) value += 200 * std::exp(-d2 / (2 * sigma * sigma));
      }
      image.at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>(std::lround(value));
    }
  }
  return image;
}

// The mean of keypoint - nearest centre over the keypoints within `radius` of one (*near of them).
Eigen::Vector2d MeanOffsetToBlobs(const ImageFeatures& features, const std::vector<Eigen::Vector2d>& centres,
                                  double radius, int* near) {
  Eigen::Vector2d offset = Eigen::Vector2d::Zero();
  *near = 0;
  for (Eigen::Index k = 0; k < features.keypoints.rows(); ++k) {
    const Eigen::Vector2d p = features.keypoints.row(k).transpose().cast<double>();
    double best = 1e9;
    Eigen::Vector2d nearest;
    for (const Eigen::Vector2d& c : centres) {
      if ((p - c).norm() < best) best = (p - c).norm(), nearest = c;
    }
    if (best < radius) offset += p - nearest, ++*near;
  }
  return *near > 0 ? Eigen::Vector2d(offset / *near) : offset;
}

}  // namespace

TEST_CASE("descriptor matching recovers a permutation, ratio and mutual tests reject ambiguity") {
  std::mt19937_64 rng(3);
  const Descriptors first = testing::RandomUnitRows(60, 128, rng);
  std::vector<int> permutation(60);
  std::iota(permutation.begin(), permutation.end(), 0);
  std::shuffle(permutation.begin(), permutation.end(), rng);
  Descriptors second = testing::RandomUnitRows(80, 128, rng);  // 20 distractors at the end
  std::normal_distribution<float> noise(0, 0.01f);
  for (int i = 0; i < 60; ++i) {
    for (int k = 0; k < 128; ++k) second(permutation[i], k) = first(i, k) + noise(rng);
    second.row(permutation[i]).normalize();
  }
  // An ambiguous twin of first[0] among the distractors.
  second.row(70) = second.row(permutation[0]);
  const std::vector<FeatureMatch> matches = MatchDescriptors(first, second, 0.8, true);
  REQUIRE(matches.size() == 59);
  for (const FeatureMatch& m : matches) {
    REQUIRE(m.index1 != 0);
    REQUIRE(static_cast<int>(m.index2) == permutation[m.index1]);
    REQUIRE(m.distance < 0.2f);
  }
  REQUIRE(MatchDescriptors(first.topRows(1), second, 0.8, true).empty());  // fewer than 2 rows
}

TEST_CASE("SIFT features of two rendered views match consistently with the true geometry") {
  const fs::path dir = testing::FreshTempDir("sift");
  const SyntheticSurvey survey = SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 1));
  const RenderedView a = survey.Render(10), b = survey.Render(11);
  WriteImage(a, dir / "a.jpg");
  WriteImage(b, dir / "b.jpg");
  SiftMatcherOptions options;
  // A resize and its mapping back; first octave 0 (half the size before OpenCV doubles it)
  // maps back the same way.
  const bool first_octave_zero = GENERATE(false, true);
  if (first_octave_zero) {
    options.first_octave = 0;
  } else {
    options.max_image_size = 480;
  }
  CAPTURE(first_octave_zero);
  const SiftMatcher matcher(options);
  const ImageFeatures fa = matcher.Extract(dir / "a.jpg"), fb = matcher.Extract(dir / "b.jpg");
  REQUIRE(fa.width == 640);
  REQUIRE(fa.size() > 500);
  REQUIRE((fa.descriptors.rowwise().norm().array() - 1.0f).abs().maxCoeff() < 1e-4f);
  REQUIRE(fa.keypoints.col(0).maxCoeff() < 640);
  const std::vector<FeatureMatch> matches = matcher.Match(fa, fb);
  const Camera& camera = survey.camera();
  const Rigid3d world_from_a = survey.images()[10].cam_from_world.Inverse();
  const Rigid3d& b_from_world = survey.images()[11].cam_from_world;
  int consistent = 0, checked = 0;
  for (const FeatureMatch& m : matches) {
    const int u = static_cast<int>(std::lround(fa.keypoints(m.index1, 0)));
    const int v = static_cast<int>(std::lround(fa.keypoints(m.index1, 1)));
    const float z = a.depth(v, u);
    if (z <= 0) continue;
    const Eigen::Vector3d world = world_from_a * Eigen::Vector3d(z * (fa.keypoints(m.index1, 0) - camera.cx) / camera.fx,
                                                                 z * (fa.keypoints(m.index1, 1) - camera.cy) / camera.fy, z);
    const Eigen::Vector2d predicted = camera.ImgFromCam(b_from_world * world);
    const Eigen::Vector2d observed(fb.keypoints(m.index2, 0), fb.keypoints(m.index2, 1));
    ++checked;
    consistent += (predicted - observed).norm() < 4.0;
  }
  CAPTURE(matches.size(), checked, consistent);
  REQUIRE(checked > 200);
  REQUIRE(consistent > 0.9 * checked);
}

// Bright Gaussian blobs at known sub-pixel centres: SIFT's blob keypoints lie at the centres
// (by symmetry), on average over the centres' sub-pixel parts. OpenCV alone puts them 0.25 px
// right of and below (its doubled first octave), and twice that after first octave 0's halving.
TEST_CASE("SIFT keypoints lie where the blobs are, with and without resizing") {
  const fs::path dir = testing::FreshTempDir("sift_blobs");
  std::mt19937_64 rng(5);
  std::vector<Eigen::Vector2d> centres;
  const cv::Mat image = RenderBlobs(1, 3.0, 300, &rng, &centres);
  REQUIRE(cv::imwrite((dir / "blobs.png").string(), image));
  SiftMatcherOptions options;
  const int mode = GENERATE(0, 1, 2);  // as is; resized to 480 px; first octave 0
  if (mode == 1) options.max_image_size = 480;
  if (mode == 2) options.first_octave = 0;
  CAPTURE(mode);
  const ImageFeatures features = SiftMatcher(options).Extract(dir / "blobs.png");
  int near = 0;
  const Eigen::Vector2d offset = MeanOffsetToBlobs(features, centres, 1.5, &near);
  REQUIRE(near >= static_cast<int>(centres.size()));
  CAPTURE(near, offset.transpose());
  REQUIRE(std::abs(offset.x()) < 0.06);
  REQUIRE(std::abs(offset.y()) < 0.06);
}

TEST_CASE("SIFT on a JPEG decoded at 1/2 and 1/4 (libjpeg's DCT scaling): keypoints where the blobs are") {
  const fs::path dir = testing::FreshTempDir("sift_reduced");
  const int m = GENERATE(1, 2);  // 640 x 480 (decoded at 1/2) or 1280 x 960 (at 1/4), the detector at 320 px
  std::mt19937_64 rng(9);
  std::vector<Eigen::Vector2d> centres;
  const double sigma = 6.0 * m;
  const cv::Mat image = RenderBlobs(m, sigma, 16 * sigma * sigma, &rng, &centres);
  REQUIRE(cv::imwrite((dir / "blobs.jpg").string(), image, {cv::IMWRITE_JPEG_QUALITY, 98}));
  CAPTURE(m);
  for (const bool reduced : {true, false}) {
    CAPTURE(reduced);
    SiftMatcherOptions options;
    options.max_image_size = 320;
    options.reduced_decode = reduced;
    const ImageFeatures features = SiftMatcher(options).Extract(dir / "blobs.jpg");
    REQUIRE(features.width == 640 * m);  // the full image's size, whatever the decode
    REQUIRE(features.height == 480 * m);
    int near = 0;
    const Eigen::Vector2d offset = MeanOffsetToBlobs(features, centres, 1.5 * m, &near);
    REQUIRE(near >= static_cast<int>(centres.size()));
    CAPTURE(near, offset.transpose());
    // A decoded pixel mapped to the corner of its block instead of its centre would be off by
    // (f - 1) / 2 = 0.5 or 1.5 pixels.
    REQUIRE(std::abs(offset.x()) < 0.1 * m);
    REQUIRE(std::abs(offset.y()) < 0.1 * m);
  }
  SiftMatcherOptions off;
  off.reduced_decode = false;
  REQUIRE(SiftMatcher(off).Key() != SiftMatcher().Key());
}

TEST_CASE("SIFT feature budget: the strongest responses, or whole scale levels from the coarsest down") {
  // Wide faint blobs (sigma 8 px, +60 grey levels) among many small bright ones (sigma 1.5 px every 10 px, +150-220):
  // with a budget below what is detected, the strongest responses are the small blobs', COLMAP's
  // rule keeps the wide blobs, which only the coarse levels see.
  const fs::path dir = testing::FreshTempDir("sift_levels");
  std::vector<Eigen::Vector2d> wide, small;
  for (int y = 60; y < 480; y += 120) {
    for (int x = 60; x < 640; x += 120) wide.emplace_back(x, y);
  }
  // A dense regular lattice, uniform at the wide blobs' scale (no holes, which the coarse levels
  // would find), 7 px or more from every wide blob's centre; amplitudes vary so that OpenCV's cut at the budget has no ties.
  std::vector<double> amplitude;
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> uniform(150.0, 220.0);
  for (int y = 5; y < 480; y += 10) {
    for (int x = 5; x < 640; x += 10) {
      small.emplace_back(x, y);
      amplitude.push_back(uniform(rng));
    }
  }
  cv::Mat image(480, 640, CV_8U);
  for (int y = 0; y < image.rows; ++y) {
    for (int x = 0; x < image.cols; ++x) {
      double value = 30;
      for (const Eigen::Vector2d& c : wide) value += 60 * std::exp(-(Eigen::Vector2d(x, y) - c).squaredNorm() / (2 * 8.0 * 8.0));
      for (size_t b = 0; b < small.size(); ++b) {
        value += amplitude[b] * std::exp(-(Eigen::Vector2d(x, y) - small[b]).squaredNorm() / (2 * 1.5 * 1.5));
      }
      image.at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>(std::lround(value));
    }
  }
  REQUIRE(cv::imwrite((dir / "levels.png").string(), image));
  const auto on_wide_blobs = [&](const ImageFeatures& features) {
    int near = 0;
    for (Eigen::Index k = 0; k < features.keypoints.rows(); ++k) {
      const Eigen::Vector2d p = features.keypoints.row(k).transpose().cast<double>();
      for (const Eigen::Vector2d& c : wide) {
        if ((p - c).norm() < 4.0) {
          ++near;
          break;
        }
      }
    }
    return static_cast<double>(near) / static_cast<double>(features.keypoints.rows());
  };
  SiftMatcherOptions options;
  REQUIRE(options.coarsest_levels);  // the default
  options.max_features = 5000;
  const ImageFeatures all = SiftMatcher(options).Extract(dir / "levels.png");
  options.max_features = static_cast<int>(wide.size());
  REQUIRE(all.keypoints.rows() > 4 * options.max_features);
  options.coarsest_levels = false;
  const ImageFeatures strongest = SiftMatcher(options).Extract(dir / "levels.png");
  options.coarsest_levels = true;
  const ImageFeatures coarsest = SiftMatcher(options).Extract(dir / "levels.png");
  CAPTURE(all.keypoints.rows(), on_wide_blobs(all), on_wide_blobs(strongest), on_wide_blobs(coarsest));
  REQUIRE(coarsest.keypoints.rows() == options.max_features);
  REQUIRE(coarsest.descriptors.rows() == options.max_features);
  REQUIRE(strongest.keypoints.rows() <= options.max_features + 2);  // OpenCV keeps ties at the cut
  REQUIRE(on_wide_blobs(coarsest) >= 0.9);
  REQUIRE(on_wide_blobs(strongest) <= 0.2);
  REQUIRE(coarsest.scales.minCoeff() > strongest.scales.maxCoeff());
}

TEST_CASE("SIFT options: first octave, the key that names the features, and tau by feature budget") {
  SiftMatcherOptions options;
  REQUIRE(SiftMatcher(options).CalibratedMinWeight() == kSiftMinWeight);
  const std::string key = SiftMatcher(options).Key();
  options.first_octave = 0;
  REQUIRE(SiftMatcher(options).Key() != key);  // features of the two never mix in a store
  options.max_features = 1024;
  REQUIRE(SiftMatcher(options).CalibratedMinWeight() == Approx(kSiftMinWeight / 4));
  options.max_features = 2 * kSiftCalibrationFeatures;
  REQUIRE(SiftMatcher(options).CalibratedMinWeight() == kSiftMinWeight);  // never above the calibration
  const std::string octave_key = SiftMatcher(options).Key();
  options.coarsest_levels = false;
  REQUIRE(SiftMatcher(options).Key() != octave_key);  // nor those of the two selections
  options.first_octave = 1;
  REQUIRE_THROWS_WITH(SiftMatcher(options), Contains("first_octave must be -1 or 0"));
}

TEST_CASE("unreadable images give a clear error naming the file") {
  const fs::path dir = testing::FreshTempDir("sift_bad");
  std::ofstream(dir / "broken.jpg") << "not a jpeg";
  const SiftMatcher matcher;
  REQUIRE_THROWS_WITH(matcher.Extract(dir / "broken.jpg"), Contains("broken.jpg"));
  REQUIRE_THROWS_WITH(matcher.Extract(dir / "absent.jpg"), Contains("cannot read image"));
  SiftMatcherOptions bad;
  bad.ratio = 1.5;
  REQUIRE_THROWS_WITH(SiftMatcher(bad), Contains("ratio must be in (0, 1]"));
}

// Two rendered views of the survey as DIR/images/f/a.jpg and b.jpg, and their collection.
ImageCollection TwoRenderedImages(const SyntheticSurvey& survey, const fs::path& dir) {
  fs::create_directories(dir / "images" / "f");
  WriteImage(survey.Render(10), dir / "images" / "f" / "a.jpg");
  WriteImage(survey.Render(11), dir / "images" / "f" / "b.jpg");
  return ImageCollection::FromFolders(dir / "images");
}

TEST_CASE("the feature store extracts each image once and re-extracts changed or damaged files") {
  const fs::path dir = testing::FreshTempDir("store");
  const SyntheticSurvey survey = SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 1));
  const ImageCollection images = TwoRenderedImages(survey, dir);
  CountingMatcher matcher;
  const FeatureStore store(dir / "features", matcher);
  store.ExtractAll(images, 2);
  REQUIRE(matcher.calls == 2);
  const ImageFeatures first = store.Get(images, 0);
  REQUIRE(matcher.calls == 2);  // reused from disk
  const FeatureStore rerun(dir / "features", matcher);
  const ImageFeatures again = rerun.Get(images, 0);
  REQUIRE(matcher.calls == 2);  // a rerun reuses it too
  REQUIRE(again.keypoints == first.keypoints);
  REQUIRE(again.scales == first.scales);
  REQUIRE(again.descriptors == first.descriptors);
  REQUIRE(again.width == first.width);
  // A damaged store file is re-extracted.
  std::ofstream(store.PathFor(images.Image(1).name), std::ios::binary | std::ios::trunc) << "junk";
  store.Get(images, 1);
  REQUIRE(matcher.calls == 3);
  // A changed image is re-extracted.
  WriteImage(survey.Render(12), dir / "images" / "f" / "a.jpg");
  fs::last_write_time(dir / "images" / "f" / "a.jpg", fs::last_write_time(dir / "images" / "f" / "a.jpg") + std::chrono::seconds(5));
  store.Get(images, 0);
  REQUIRE(matcher.calls == 4);
}

// The two images of TwoRenderedImages with headings: a's yaw given, b without attitude.
ImageCollection WithHeading(const ImageCollection& images, double yaw_a) {
  std::vector<ImageInfo> infos = images.images();
  infos[0].attitude_deg = Eigen::Vector3d(0.5, -89.0, yaw_a);
  infos[1].attitude_deg.reset();
  return ImageCollection::FromImages(std::move(infos), {"f"}, images.images_root());
}

TEST_CASE("a matcher that turns images gets each image's heading, and a changed heading re-extracts it") {
  const fs::path dir = testing::FreshTempDir("store_turned");
  const SyntheticSurvey survey = SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 1));
  const ImageCollection images = WithHeading(TwoRenderedImages(survey, dir), 250.0);
  TurningMatcher matcher;
  const FeatureStore store(dir / "features", matcher);
  store.ExtractAll(images, 1);
  REQUIRE(matcher.turns.size() == 2);
  std::vector<std::optional<double>> sorted = matcher.turns;
  std::sort(sorted.begin(), sorted.end());
  REQUIRE(sorted == std::vector<std::optional<double>>{0.0, 250.0});  // b has no heading: not turned
  // Stored with its turn, and reused while the heading is unchanged.
  const ImageFeatures a = FeatureStore(dir / "features", matcher).Get(images, 0);
  REQUIRE(a.turn_deg == 250.0);
  REQUIRE(matcher.turns.size() == 2);
  // A heading edited in the metadata re-extracts the image, turned the new way.
  const ImageCollection edited = WithHeading(images, 70.0);
  REQUIRE(store.Get(edited, 0).turn_deg == 70.0);
  REQUIRE(matcher.turns.size() == 3);
  REQUIRE(matcher.turns.back() == 70.0);
  // A matcher that does not turn images is never asked to, whatever the metadata says.
  CountingMatcher plain;
  REQUIRE(FeatureStore(dir / "plain", plain).Get(images, 0).turn_deg == 0.0);
  REQUIRE(plain.calls == 1);
  // Features turned other than asked are refused, and nothing is stored for them.
  TurningMatcher liar;
  liar.misreport = 90;
  const FeatureStore lying(dir / "lying", liar);
  REQUIRE_THROWS_WITH(lying.Get(images, 0), Contains("turned by 340 degrees, asked for 250"));
  REQUIRE_FALSE(fs::exists(lying.PathFor(images.Image(0).name)));
  // Put checks the turn against the one the store's matcher would use.
  ImageFeatures put = a;
  put.turn_deg = 0;
  REQUIRE_THROWS_WITH(store.Put(images, 0, put), Contains("turns this image by 250 (its heading)"));
  put.turn_deg = 250;
  REQUIRE_THROWS_WITH(FeatureStore(dir / "plain", plain).Put(images, 0, put), Contains("does not turn images"));
  put.turn_deg = std::numeric_limits<double>::infinity();
  REQUIRE_THROWS(store.Put(images, 0, put));
}

TEST_CASE("a feature file of version 1 (before turns) still reads, as unturned") {
  const fs::path dir = testing::FreshTempDir("store_v1");
  // Version 1's payload: the image stamp, size, descriptor size and the three arrays, no turn.
  BinaryWriter writer;
  writer.Write<uint64_t>(1234);
  writer.Write<int64_t>(-5);
  writer.Write<int32_t>(640);
  writer.Write<int32_t>(480);
  writer.Write<uint64_t>(2);
  const std::vector<float> keypoints = {1.5f, 2.5f, 600.f, 470.f}, scales = {3.f, 4.f};
  const std::vector<float> descriptors = {0.6f, 0.8f, 1.f, 0.f};
  writer.WriteArray(keypoints.data(), keypoints.size());
  writer.WriteArray(scales.data(), scales.size());
  writer.WriteArray(descriptors.data(), descriptors.size());
  WriteBinaryFile(dir / "old.g3f", "G3ARFEAT", 1, writer.buffer());
  uint64_t size = 0;
  int64_t mtime = 0;
  const ImageFeatures old = FeatureStore::Load(dir / "old.g3f", &size, &mtime);
  REQUIRE(size == 1234);
  REQUIRE(mtime == -5);
  REQUIRE(old.size() == 2);
  REQUIRE(old.keypoints(1, 0) == 600.f);
  REQUIRE(old.descriptors(0, 1) == 0.8f);
  REQUIRE(old.turn_deg == 0.0);
  // Saved now, the turn round-trips with everything else.
  ImageFeatures turned = old;
  turned.turn_deg = -33.25;
  FeatureStore::Save(dir / "new.g3f", turned, size, mtime);
  const ImageFeatures back = FeatureStore::Load(dir / "new.g3f", &size, &mtime);
  REQUIRE(back.turn_deg == -33.25);
  REQUIRE(back.keypoints == turned.keypoints);
  REQUIRE(back.scales == turned.scales);
  REQUIRE(back.descriptors == turned.descriptors);
  REQUIRE(back.width == 640);
  REQUIRE(back.height == 480);
}

TEST_CASE("features made elsewhere and put into the store are what it returns and malformed ones are refused") {
  const fs::path dir = testing::FreshTempDir("store_put");
  const SyntheticSurvey survey = SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 1));
  const ImageCollection images = TwoRenderedImages(survey, dir);
  CountingMatcher matcher;
  const FeatureStore store(dir / "features", matcher);

  ImageFeatures made;
  made.width = 640;
  made.height = 480;
  made.keypoints.resize(3, 2);
  made.keypoints << 10.25f, 20.5f, 300.f, 400.75f, 639.f, 0.f;
  made.scales = Eigen::Vector3f(2.5f, 4.f, 8.f);
  made.descriptors = Eigen::MatrixXf::Random(3, 128).cwiseAbs();
  made.descriptors.rowwise().normalize();
  store.Put(images, 0, made);
  const ImageFeatures got = FeatureStore(dir / "features", matcher).Get(images, 0);
  REQUIRE(matcher.calls == 0);  // nothing extracted: the stored features are returned
  REQUIRE(got.width == 640);
  REQUIRE(got.height == 480);
  REQUIRE(got.keypoints == made.keypoints);
  REQUIRE(got.scales == made.scales);
  REQUIRE(got.descriptors == made.descriptors);
  // A later change to the image makes the store extract it as usual.
  fs::last_write_time(images.ImagePath(0), fs::last_write_time(images.ImagePath(0)) + std::chrono::seconds(5));
  store.Get(images, 0);
  REQUIRE(matcher.calls == 1);

  ImageFeatures bad = made;
  bad.scales.resize(2);
  REQUIRE_THROWS_WITH(store.Put(images, 1, bad), Contains("3 keypoints, 2 scales and 3 descriptors"));
  bad = made;
  bad.keypoints(1, 0) = std::numeric_limits<float>::quiet_NaN();
  REQUIRE_THROWS_WITH(store.Put(images, 1, bad), Contains("keypoint 1 is not finite"));
  bad = made;
  bad.descriptors.row(2) *= 2.0f;
  REQUIRE_THROWS_WITH(store.Put(images, 1, bad), Contains("descriptor 2 has norm 2"));
  bad = made;
  bad.width = 0;
  REQUIRE_THROWS_WITH(store.Put(images, 1, bad), Contains("image size 0 x 480"));
  REQUIRE_FALSE(fs::exists(store.PathFor(images.Image(1).name)));  // nothing stored for a refused put
  REQUIRE_THROWS_WITH(store.Put(images, 7, made), Contains("image id 7 out of range"));
}
