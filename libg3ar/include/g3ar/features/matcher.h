// Local features and their matching behind one interface (docs/architecture.md, "features/"):
// keypoints and descriptors are extracted once per image, pairs are matched from them.
// SiftMatcher (sift_matcher.h) is the classical implementation; TorchScriptMatcher runs learned
// extractors and matchers. The descriptor matching here is shared by both.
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
  // Degrees the image was turned (clockwise as displayed, about its centre) before detection:
  // matchers that are not rotation invariant see every image at a common heading
  // (Matcher::TurnsImages). The keypoints above are in the unturned image's pixels all the same;
  // the turn lets the matcher place them as its network saw them.
  double turn_deg = 0;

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
  // Whether this matcher wants each image turned to a common heading before detection (its
  // network is not rotation invariant, so two photos of one place taken flying opposite ways
  // would not match): FeatureStore then calls ExtractTurned for every image, with its heading (the
  // yaw of its metadata; 0 for an image without one), and refuses features turned otherwise.
  virtual bool TurnsImages() const { return false; }
  // Features of the image turned clockwise by turn_deg before detection, keypoints in the
  // unturned image's pixels and ImageFeatures::turn_deg set. This default ignores the turn (a
  // matcher that turns images overrides it).
  virtual ImageFeatures ExtractTurned(const std::filesystem::path& image_path, double turn_deg) const;
  virtual std::vector<FeatureMatch> Match(const ImageFeatures& first,
                                          const ImageFeatures& second) const = 0;
  // Guided matching: matches among the pairs the prior admits. This default keeps the matches
  // of Match() that it admits; matchers that can search under the constraint override it.
  virtual std::vector<FeatureMatch> MatchGuided(const ImageFeatures& first, const ImageFeatures& second,
                                                const GuidedMatchingPrior& prior) const;
};

using DescriptorMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// Nearest-neighbour matching of unit-norm descriptors (|a - b|^2 = 2 - 2 a.b): the ratio test on
// distances, optional mutual check. On CPUs with AVX-512 (VNNI, or BW without it), non-negative
// descriptors (SIFT, RootSIFT) are compared as 7-bit integers (similarities within ~1e-3 of the
// float ones); otherwise from one float matrix product.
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
