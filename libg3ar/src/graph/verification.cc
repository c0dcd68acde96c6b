#include "g3ar/graph/verification.h"

#include <algorithm>

#include <opencv2/calib3d.hpp>

#include "g3ar/core/error.h"

namespace g3ar {

void VerificationOptions::Check() const {
  G3AR_CHECK_ARG(max_epipolar_error > 0, "VerificationOptions.max_epipolar_error must be > 0");
  G3AR_CHECK_ARG(confidence > 0 && confidence < 1, "VerificationOptions.confidence must be in (0, 1)");
  G3AR_CHECK_ARG(max_iterations > 0 && grid_size >= 1 && min_weight >= 0 && min_matches >= 8,
                 "VerificationOptions: iterations, grid size, tau and min_matches (>= 8) out of range");
}

double GridCoverage(const std::vector<Eigen::Vector2f>& points, int width, int height, int grid_size) {
  G3AR_CHECK_ARG(width > 0 && height > 0 && grid_size >= 1, "grid coverage needs a positive image and grid size");
  std::vector<uint8_t> cells(static_cast<size_t>(grid_size) * grid_size, 0);
  for (const Eigen::Vector2f& p : points) {
    const int cx = std::clamp(static_cast<int>((p.x() + 0.5f) * grid_size / width), 0, grid_size - 1);
    const int cy = std::clamp(static_cast<int>((p.y() + 0.5f) * grid_size / height), 0, grid_size - 1);
    cells[static_cast<size_t>(cy) * grid_size + cx] = 1;
  }
  return static_cast<double>(std::count(cells.begin(), cells.end(), 1)) / cells.size();
}

VerificationResult WeighInliers(const ImageFeatures& first, const ImageFeatures& second,
                                std::vector<std::pair<uint32_t, uint32_t>> inliers,
                                uint32_t num_matches, const VerificationOptions& options) {
  VerificationResult result;
  result.num_matches = num_matches;
  result.num_inliers = static_cast<uint32_t>(inliers.size());
  std::vector<Eigen::Vector2f> p1, p2;
  for (const auto& [i, j] : inliers) {
    G3AR_CHECK_ARG(i < first.size() && j < second.size(), "inlier ({}, {}) outside the keypoints ({}, {})", i,
                   j, first.size(), second.size());
    p1.push_back(first.keypoints.row(i).transpose());
    p2.push_back(second.keypoints.row(j).transpose());
  }
  result.coverage1 = GridCoverage(p1, first.width, first.height, options.grid_size);
  result.coverage2 = GridCoverage(p2, second.width, second.height, options.grid_size);
  result.weight = result.num_inliers * std::max(result.coverage1, result.coverage2);
  result.verified = result.weight >= options.min_weight;
  result.inliers = std::move(inliers);
  return result;
}

VerificationResult VerifyPair(const ImageFeatures& first, const ImageFeatures& second,
                              const std::vector<FeatureMatch>& matches, const VerificationOptions& options) {
  if (static_cast<int>(matches.size()) < options.min_matches) {
    VerificationResult result;
    result.num_matches = static_cast<uint32_t>(matches.size());
    return result;
  }
  std::vector<cv::Point2f> p1, p2;
  p1.reserve(matches.size());
  p2.reserve(matches.size());
  for (const FeatureMatch& m : matches) {
    p1.emplace_back(first.keypoints(m.index1, 0), first.keypoints(m.index1, 1));
    p2.emplace_back(second.keypoints(m.index2, 0), second.keypoints(m.index2, 1));
  }
  cv::UsacParams params;
  params.sampler = cv::SAMPLING_UNIFORM;
  params.score = cv::SCORE_METHOD_MAGSAC;
  params.loMethod = cv::LOCAL_OPTIM_SIGMA;
  params.threshold = options.max_epipolar_error;
  params.confidence = options.confidence;
  params.maxIterations = options.max_iterations;
  params.isParallel = false;
  std::vector<uchar> mask;
  cv::Mat F;
  try {
    F = cv::findFundamentalMat(p1, p2, mask, params);
  } catch (const cv::Exception&) {
    F = cv::Mat();
  }
  std::vector<std::pair<uint32_t, uint32_t>> inliers;
  if (!F.empty() && mask.size() == matches.size()) {
    for (size_t k = 0; k < matches.size(); ++k) {
      if (mask[k]) inliers.emplace_back(matches[k].index1, matches[k].index2);
    }
  }
  return WeighInliers(first, second, std::move(inliers), static_cast<uint32_t>(matches.size()), options);
}

}  // namespace g3ar
