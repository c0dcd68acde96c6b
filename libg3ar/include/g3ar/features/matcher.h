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

struct FeatureMatch {
  uint32_t index1 = 0, index2 = 0;  // keypoint indices in the first and second image
  float distance = 0;
};

class Matcher {
 public:
  virtual ~Matcher() = default;
  // Identifies the matcher and its settings (features stored under one key are reused only by a
  // matcher with the same key).
  virtual std::string Key() const = 0;
  // Throws std::runtime_error when the image is missing or cannot be decoded.
  virtual ImageFeatures Extract(const std::filesystem::path& image_path) const = 0;
  virtual std::vector<FeatureMatch> Match(const ImageFeatures& first,
                                          const ImageFeatures& second) const = 0;
};

struct SiftMatcherOptions {
  int max_image_size = 1600;  // longer side the image is resized to before extraction
  int max_features = 4096;
  // SIFT's DoG contrast threshold (OpenCV's default is 0.04); lower finds more features in weak
  // texture, as COLMAP's default does.
  double contrast_threshold = 0.02;
  double ratio = 0.8;         // Lowe's ratio test on descriptor distances
  bool mutual = true;         // keep only mutual nearest neighbours
  bool root_sift = true;      // Hellinger-normalised descriptors (RootSIFT)
  void Check() const;
};

class SiftMatcher : public Matcher {
 public:
  explicit SiftMatcher(const SiftMatcherOptions& options = {});
  std::string Key() const override;
  ImageFeatures Extract(const std::filesystem::path& image_path) const override;
  std::vector<FeatureMatch> Match(const ImageFeatures& first,
                                  const ImageFeatures& second) const override;
  const SiftMatcherOptions& options() const { return options_; }

 private:
  SiftMatcherOptions options_;
};

// Nearest-neighbour matching of unit-norm descriptors: distances from one matrix product
// (|a - b|^2 = 2 - 2 a.b), ratio test, optional mutual check.
std::vector<FeatureMatch> MatchDescriptors(
    const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>& first,
    const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>& second,
    double ratio, bool mutual);

}  // namespace g3ar
