// Geometric verification of an image pair (DESIGN.md, "The method"): tentative matches, a
// fundamental matrix with USAC MAGSAC, inliers M; rho_i is the fraction of the cells of a grid
// over image i that hold an inlier; w_ij = |M| * max(rho_i, rho_j); the pair is kept when
// w_ij >= tau (200). The inlier matches are returned for later stages.
#pragma once

#include <cstdint>
#include <utility>
#include <vector>

#include "g3ar/features/matcher.h"

namespace g3ar {

struct VerificationOptions {
  double max_epipolar_error = 2.0;  // pixels of the original image (MAGSAC threshold)
  double confidence = 0.999;
  int max_iterations = 5000;
  int grid_size = 10;               // coverage grid: grid_size x grid_size cells per image
  double min_weight = 200.0;        // tau
  int min_matches = 15;             // fewer tentative matches: not verified, no model fitted
  void Check() const;
};

struct VerificationResult {
  uint32_t num_matches = 0;   // tentative
  uint32_t num_inliers = 0;   // |M|
  double coverage1 = 0, coverage2 = 0;  // rho_i, rho_j
  double weight = 0;          // w_ij (0 when no model was found)
  bool verified = false;      // weight >= tau
  std::vector<std::pair<uint32_t, uint32_t>> inliers;  // keypoint indices (first, second)
};

// Fraction of grid cells of a width x height image holding at least one of `points`.
double GridCoverage(const std::vector<Eigen::Vector2f>& points, int width, int height, int grid_size);

// w_ij and the verdict from known inliers (used by VerifyPair; exposed for tests and for
// matchers that verify by other means).
VerificationResult WeighInliers(const ImageFeatures& first, const ImageFeatures& second,
                                std::vector<std::pair<uint32_t, uint32_t>> inliers,
                                uint32_t num_matches, const VerificationOptions& options);

// Fits F to the matches with cv::USAC_MAGSAC and weighs the inliers.
VerificationResult VerifyPair(const ImageFeatures& first, const ImageFeatures& second,
                              const std::vector<FeatureMatch>& matches,
                              const VerificationOptions& options);

}  // namespace g3ar
