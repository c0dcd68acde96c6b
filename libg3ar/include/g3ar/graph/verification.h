// Geometric verification of an image pair (docs/graph.md): tentative matches, a
// fundamental matrix with USAC MAGSAC, inliers M; rho_i is the fraction of the cells of a grid
// over image i that hold an inlier; w_ij = |M| * max(rho_i, rho_j); the pair is kept when
// w_ij >= tau (200 in the paper, for LightGlue matches; each matcher states its own calibrated
// tau, Matcher::CalibratedMinWeight). The inlier matches are returned for later stages.
#pragma once

#include <cstdint>
#include <optional>
#include <utility>
#include <vector>

#include "g3ar/features/matcher.h"

namespace g3ar {

struct VerificationOptions {
  double max_epipolar_error = 2.0;  // pixels of the original image (MAGSAC threshold)
  double confidence = 0.999;        // MAGSAC confidence: a higher one draws more samples
  int max_iterations = 5000;        // MAGSAC iterations at most
  int grid_size = 10;               // coverage grid: grid_size x grid_size cells per image
  // tau; unset: the matcher's CalibratedMinWeight() (SIFT 15; 200, the paper's value, for
  // learned matchers and where no matcher is known).
  std::optional<double> min_weight;
  int min_matches = 15;             // fewer tentative matches: not verified, no model fitted
  // Guided matching (as COLMAP's guided_matching, off by default as there): once F is found,
  // the pair is matched again among keypoint pairs within max_epipolar_error of F and within
  // guided_window (a fraction of the larger image side) of where the inliers nearby predict
  // them (the median shift of the guided_neighbours nearest inliers within
  // guided_neighbour_radius), with the ratio and mutual tests over those candidates only; M
  // gains the guided matches between keypoints it leaves free. The window keeps keypoints from
  // pairing with look-alikes elsewhere on their epipolar lines (repeated texture), keypoints
  // with no inlier nearby are not matched at all, and the descriptor limit
  // (guided_distance_quantile) keeps a keypoint whose partner was not detected from pairing
  // with whatever else the window holds. Only for pairs whose first estimate is already
  // convincing (>= guided_min_inliers inliers making up >= guided_min_inlier_ratio of the
  // tentative matches), so a chance F between unrelated views is never densified.
  // Measured on synthetic ground truth (docs/graph.md): without these limits most added
  // matches are wrong; with them few are added.
  bool guided_matching = false;
  int guided_min_inliers = 30;            // first-estimate inliers a pair needs for guided matching
  double guided_min_inlier_ratio = 0.25;  // inliers / tentative matches needed for guided matching
  double guided_window = 0.02;           // 0: epipolar constraint only
  // Guided matches must be at least as alike as this quantile of the first inliers' descriptor
  // distances (0: no limit).
  double guided_distance_quantile = 0.9;
  int guided_neighbours = 4;              // nearest inliers whose median shift predicts a partner
  double guided_neighbour_radius = 0.08;  // radius of that search, a fraction of the larger side
  void Check() const;
};

struct VerificationResult {
  uint32_t num_matches = 0;   // tentative
  uint32_t num_inliers = 0;   // |M|
  double coverage1 = 0, coverage2 = 0;  // rho_i, rho_j
  double weight = 0;          // w_ij (0 when no model was found)
  bool verified = false;      // weight >= tau
  bool guided = false;        // the inliers come from guided matching
  Eigen::Matrix3d F = Eigen::Matrix3d::Zero();  // x2^T F x1 = 0; zero when no model was found
  // For verified pairs: the homography from the first image's normalised coordinates (x / width,
  // y / height, both in [0, 1]) to the second's, fitted to the inliers (FitOverlapHomography);
  // zero when none was fitted. It predicts how much the images overlap (PredictedOverlap), which
  // the graph's predicted propagation composes along paths of edges.
  Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
  std::vector<std::pair<uint32_t, uint32_t>> inliers;  // keypoint indices (first, second)
};

// Fraction of grid cells of a width x height image holding at least one of `points`.
double GridCoverage(const std::vector<Eigen::Vector2f>& points, int width, int height, int grid_size);

// w_ij and the verdict from known inliers (used by VerifyPair; exposed for tests and for
// matchers that verify by other means).
VerificationResult WeighInliers(const ImageFeatures& first, const ImageFeatures& second,
                                std::vector<std::pair<uint32_t, uint32_t>> inliers,
                                uint32_t num_matches, const VerificationOptions& options);

// Fits F to the matches with cv::USAC_MAGSAC and weighs the inliers (no guided matching).
VerificationResult VerifyPair(const ImageFeatures& first, const ImageFeatures& second,
                              const std::vector<FeatureMatch>& matches,
                              const VerificationOptions& options);

// The homography between normalised coordinates (VerificationResult::H) fitted to the inlier
// matches with RANSAC (2% of the image's side); zero with fewer than 8 inliers or no fit. Exact for
// a planar scene; with relief it is the dominant plane's, enough to predict footprint overlap.
Eigen::Matrix3d FitOverlapHomography(const ImageFeatures& first, const ImageFeatures& second,
                                     const std::vector<std::pair<uint32_t, uint32_t>>& inliers);

// How much two images overlap if `H` maps the first's normalised coordinates to the second's: the
// fraction of a grid x grid sample of the first image that H maps inside the second (in front of
// it), and the same for the second image under H^-1, the smaller of the two. 0 for a zero, singular
// or non-finite H.
double PredictedOverlap(const Eigen::Matrix3d& H, int grid = 8);

// Where the inliers predict each first-image keypoint in the second image: plus the median
// shift of its `neighbours` nearest inliers within max_distance pixels (NaN when there are fewer).
Eigen::Matrix<float, Eigen::Dynamic, 2, Eigen::RowMajor> PredictFromInliers(
    const ImageFeatures& first, const ImageFeatures& second, const std::vector<std::pair<uint32_t, uint32_t>>& inliers,
    int neighbours, double max_distance);

// Matches the pair with `matcher`, fits F, and (options.guided_matching) matches it again under F.
VerificationResult VerifyPair(const ImageFeatures& first, const ImageFeatures& second, const Matcher& matcher,
                              const VerificationOptions& options);

}  // namespace g3ar
