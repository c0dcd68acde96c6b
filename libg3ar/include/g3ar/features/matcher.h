// Local features and their matching behind one interface (DESIGN.md, "features/"): keypoints
// and descriptors are extracted once per image, pairs are matched from them. SiftMatcher is the
// classical implementation (OpenCV SIFT, RootSIFT, ratio test, mutual nearest neighbours,
// descriptor distances from one matrix product).
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace g3ar {

struct ImageFeatures {
  int width = 0, height = 0;  // of the original image
  // Keypoints in original-image pixels (first pixel centre at (0, 0)), one per row.
  Eigen::Matrix<float, Eigen::Dynamic, 2, Eigen::RowMajor> keypoints;
  Eigen::VectorXf scales;  // keypoint size in original pixels
  // One unit-norm descriptor per row.
  Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> descriptors;

  size_t size() const { return static_cast<size_t>(keypoints.rows()); }
};

// What guided matching may use: pairs must lie within max_epipolar_error pixels (Sampson
// distance) of the fundamental matrix F (x2^T F x1 = 0, original-image pixels) and, when
// predicted positions are given (one per first-image keypoint, in second-image pixels; NaN: no
// prediction, so no partner), within max_prediction_error pixels of the prediction.
struct GuidedMatchingPrior {
  Eigen::Matrix3d F = Eigen::Matrix3d::Zero();
  double max_epipolar_error = 2.0;
  Eigen::Matrix<float, Eigen::Dynamic, 2, Eigen::RowMajor> predicted;  // empty: F only
  double max_prediction_error = 0;
  // Largest descriptor distance a guided match may have (0: no limit). Few candidates compete
  // under the constraint, so the ratio test alone would let a keypoint whose partner was not
  // detected pair with whatever lies nearby.
  double max_descriptor_distance = 0;
};

struct FeatureMatch {
  uint32_t index1 = 0, index2 = 0;  // keypoint indices in the first and second image
  float distance = 0;
};

// The paper's verification threshold tau, for ALIKED + LightGlue matches.
constexpr double kPaperMinWeight = 200.0;
// tau for SiftMatcher, calibrated on synthetic ground truth (docs/graph.md): SIFT finds far
// fewer correct matches than LightGlue, so its w_ij are about ten times smaller; views without
// overlap stay below 3 and 95% of the pairs with >= 30% overlap reach 20.
// It was measured at the default 4,096 features; w scales with the number of features, and
// SiftMatcher scales it with max_features (3.75 at 1,024, as measured on `large`).
constexpr double kSiftMinWeight = 15.0;
constexpr int kSiftCalibrationFeatures = 4096;

class Matcher {
 public:
  virtual ~Matcher() = default;
  // The tau at which this matcher's w_ij separates views that overlap from views that do not
  // (w_ij grows with the number of correct matches a matcher finds).
  virtual double CalibratedMinWeight() const { return kPaperMinWeight; }
  // Identifies the matcher and its settings (features stored under one key are reused only by a
  // matcher with the same key).
  virtual std::string Key() const = 0;
  // Throws std::runtime_error when the image is missing or cannot be decoded.
  virtual ImageFeatures Extract(const std::filesystem::path& image_path) const = 0;
  virtual std::vector<FeatureMatch> Match(const ImageFeatures& first,
                                          const ImageFeatures& second) const = 0;
  // Guided matching: matches among the pairs the prior admits. This default keeps the matches
  // of Match() that it admits; matchers that can search under the constraint override it.
  virtual std::vector<FeatureMatch> MatchGuided(const ImageFeatures& first, const ImageFeatures& second,
                                                const GuidedMatchingPrior& prior) const;
};

struct SiftMatcherOptions {
  int max_image_size = 1600;  // longer side the image is resized to before extraction
  int max_features = 4096;
  // SIFT's DoG contrast threshold (OpenCV's default is 0.04); lower finds more features in weak
  // texture, as COLMAP's default does.
  double contrast_threshold = 0.02;
  double ratio = 0.8;         // Lowe's ratio test on descriptor distances
  // Ratio test of guided matching, among the candidates that satisfy F only: far fewer
  // distractors compete there, so it can be looser.
  double guided_ratio = 0.9;
  bool mutual = true;         // keep only mutual nearest neighbours
  bool root_sift = true;      // Hellinger-normalised descriptors (RootSIFT)
  // First octave of the scale space, as COLMAP's first_octave: -1 (OpenCV's SIFT doubles the
  // image first) or 0 (the image's own resolution, for speed: the image is halved before
  // OpenCV doubles it, so the scale space holds a quarter of the pixels; keypoints are located
  // at half the precision of -1's finest octave, and the finest details are not detected).
  int first_octave = -1;
  void Check() const;
};

class SiftMatcher : public Matcher {
 public:
  explicit SiftMatcher(const SiftMatcherOptions& options = {});
  std::string Key() const override;
  // kSiftMinWeight, scaled by max_features / kSiftCalibrationFeatures below the calibration's.
  double CalibratedMinWeight() const override;
  ImageFeatures Extract(const std::filesystem::path& image_path) const override;
  std::vector<FeatureMatch> Match(const ImageFeatures& first,
                                  const ImageFeatures& second) const override;
  // The ratio and mutual tests among the pairs that satisfy F, so matches a ratio test over
  // the whole image rejected (repeated texture) are found again.
  std::vector<FeatureMatch> MatchGuided(const ImageFeatures& first, const ImageFeatures& second,
                                        const GuidedMatchingPrior& prior) const override;
  const SiftMatcherOptions& options() const { return options_; }

 private:
  SiftMatcherOptions options_;
};

using DescriptorMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// Nearest-neighbour matching of unit-norm descriptors (|a - b|^2 = 2 - 2 a.b): the ratio test on
// distances, optional mutual check. On CPUs with AVX-512 VNNI, non-negative descriptors (SIFT,
// RootSIFT) are compared as 7-bit integers (similarities within ~1e-3 of the float ones);
// otherwise from one float matrix product.
std::vector<FeatureMatch> MatchDescriptors(const DescriptorMatrix& first, const DescriptorMatrix& second,
                                           double ratio, bool mutual);

// The same among the pairs the prior admits (a first descriptor with a single admissible
// candidate passes the ratio test), within the prior's max_descriptor_distance.
std::vector<FeatureMatch> MatchDescriptorsGuided(const ImageFeatures& first, const ImageFeatures& second,
                                                 const GuidedMatchingPrior& prior, double ratio, bool mutual);

// Whether the prior admits keypoint i of the first image at x1 with x2.
bool Admits(const GuidedMatchingPrior& prior, uint32_t i, const Eigen::Vector2d& x1, const Eigen::Vector2d& x2);

// Sampson distance (pixels) of x1 <-> x2 to F, x2^T F x1 = 0.
double SampsonError(const Eigen::Matrix3d& F, const Eigen::Vector2d& x1, const Eigen::Vector2d& x2);

}  // namespace g3ar
