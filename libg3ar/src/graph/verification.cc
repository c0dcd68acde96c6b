#include "g3ar/graph/verification.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/LU>
#include <opencv2/calib3d.hpp>

#include "g3ar/core/error.h"

namespace g3ar {
namespace {
// A 3 x 3 CV_64F cv::Mat (what findFundamentalMat and findHomography return) as Eigen.
Eigen::Matrix3d ToEigen3x3(const cv::Mat& m) {
  Eigen::Matrix3d out;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) out(r, c) = m.at<double>(r, c);
  }
  return out;
}
}  // namespace

void VerificationOptions::Check() const {
  G3AR_CHECK_ARG(max_epipolar_error > 0, "VerificationOptions.max_epipolar_error must be > 0");
  G3AR_CHECK_ARG(confidence > 0 && confidence < 1, "VerificationOptions.confidence must be in (0, 1)");
  G3AR_CHECK_ARG(max_iterations > 0 && grid_size >= 1 && min_weight.value_or(0) >= 0 && min_matches >= 8,
                 "VerificationOptions: iterations, grid size, tau and min_matches (>= 8) out of range");
  G3AR_CHECK_ARG(guided_min_inliers >= 8 && guided_min_inlier_ratio >= 0 && guided_min_inlier_ratio <= 1,
                 "VerificationOptions: guided_min_inliers must be >= 8 and guided_min_inlier_ratio in [0, 1]");
  G3AR_CHECK_ARG(guided_distance_quantile >= 0 && guided_distance_quantile <= 1,
                 "VerificationOptions.guided_distance_quantile must be in [0, 1]");
  G3AR_CHECK_ARG(guided_window >= 0 && guided_neighbours >= 1 && guided_neighbour_radius > 0,
                 "VerificationOptions: guided_window >= 0, guided_neighbours >= 1, guided_neighbour_radius > 0");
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
  result.verified = result.weight >= options.min_weight.value_or(kPaperMinWeight);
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
  const bool found = !F.empty() && F.rows == 3 && F.cols == 3 && mask.size() == matches.size();
  if (found) {
    for (size_t k = 0; k < matches.size(); ++k) {
      if (mask[k]) inliers.emplace_back(matches[k].index1, matches[k].index2);
    }
  }
  VerificationResult result =
      WeighInliers(first, second, std::move(inliers), static_cast<uint32_t>(matches.size()), options);
  if (found) result.F = ToEigen3x3(F);
  if (result.verified) result.H = FitOverlapHomography(first, second, result.inliers);
  return result;
}

Eigen::Matrix<float, Eigen::Dynamic, 2, Eigen::RowMajor> PredictFromInliers(
    const ImageFeatures& first, const ImageFeatures& second, const std::vector<std::pair<uint32_t, uint32_t>>& inliers,
    int neighbours, double max_distance) {
  G3AR_CHECK_ARG(neighbours >= 1 && max_distance > 0, "PredictFromInliers needs neighbours >= 1 and max_distance > 0");
  Eigen::Matrix<float, Eigen::Dynamic, 2, Eigen::RowMajor> predicted(first.size(), 2);
  predicted.setConstant(std::numeric_limits<float>::quiet_NaN());
  if (inliers.empty()) return predicted;
  std::vector<Eigen::Vector2f> from, shift;
  for (const auto& [i, j] : inliers) {
    G3AR_CHECK_ARG(i < first.size() && j < second.size(), "inlier ({}, {}) outside the keypoints", i, j);
    from.push_back(first.keypoints.row(i).transpose());
    shift.push_back(second.keypoints.row(j).transpose() - first.keypoints.row(i).transpose());
  }
  const float limit = static_cast<float>(max_distance * max_distance);
  std::vector<std::pair<float, uint32_t>> near;
  std::vector<float> dx, dy;
  for (Eigen::Index k = 0; k < first.keypoints.rows(); ++k) {
    const Eigen::Vector2f x = first.keypoints.row(k).transpose();
    near.clear();
    for (uint32_t m = 0; m < from.size(); ++m) {
      const float d = (from[m] - x).squaredNorm();
      if (d <= limit) near.emplace_back(d, m);
    }
    if (static_cast<int>(near.size()) < neighbours) continue;
    std::nth_element(near.begin(), near.begin() + (neighbours - 1), near.end());
    dx.clear();
    dy.clear();
    for (int n = 0; n < neighbours; ++n) {
      dx.push_back(shift[near[n].second].x());
      dy.push_back(shift[near[n].second].y());
    }
    std::nth_element(dx.begin(), dx.begin() + dx.size() / 2, dx.end());
    std::nth_element(dy.begin(), dy.begin() + dy.size() / 2, dy.end());
    predicted.row(k) << x.x() + dx[dx.size() / 2], x.y() + dy[dy.size() / 2];
  }
  return predicted;
}

Eigen::Matrix3d FitOverlapHomography(const ImageFeatures& first, const ImageFeatures& second,
                                     const std::vector<std::pair<uint32_t, uint32_t>>& inliers) {
  if (inliers.size() < 8 || first.width <= 0 || first.height <= 0 || second.width <= 0 || second.height <= 0) {
    return Eigen::Matrix3d::Zero();
  }
  std::vector<cv::Point2f> p1, p2;
  p1.reserve(inliers.size());
  p2.reserve(inliers.size());
  for (const auto& [i, j] : inliers) {
    p1.emplace_back(first.keypoints(i, 0) / first.width, first.keypoints(i, 1) / first.height);
    p2.emplace_back(second.keypoints(j, 0) / second.width, second.keypoints(j, 1) / second.height);
  }
  cv::Mat H;
  try {
    H = cv::findHomography(p1, p2, cv::RANSAC, 0.02, cv::noArray(), 500, 0.995);
  } catch (const cv::Exception&) {
    return Eigen::Matrix3d::Zero();
  }
  if (H.empty() || H.rows != 3 || H.cols != 3) return Eigen::Matrix3d::Zero();
  const Eigen::Matrix3d result = ToEigen3x3(H);
  return result.allFinite() ? result : Eigen::Matrix3d::Zero();
}

namespace {
// Fraction of a grid x grid sample of the unit square that H maps inside the unit square.
double MappedInside(const Eigen::Matrix3d& H, int grid) {
  int inside = 0;
  for (int y = 0; y < grid; ++y) {
    for (int x = 0; x < grid; ++x) {
      const Eigen::Vector3d q = H * Eigen::Vector3d((x + 0.5) / grid, (y + 0.5) / grid, 1.0);
      if (!(q.z() > 1e-12)) continue;  // behind the second camera (or not finite)
      const double u = q.x() / q.z(), v = q.y() / q.z();
      if (u >= 0 && u <= 1 && v >= 0 && v <= 1) ++inside;
    }
  }
  return static_cast<double>(inside) / (grid * grid);
}
}  // namespace

double PredictedOverlap(const Eigen::Matrix3d& H, int grid) {
  G3AR_CHECK_ARG(grid >= 1, "PredictedOverlap: grid must be >= 1, got {}", grid);
  if (!H.allFinite() || H.isZero()) return 0;
  const double det = H.determinant();
  if (!std::isfinite(det) || std::abs(det) < 1e-12 * std::pow(H.norm(), 3)) return 0;
  // Both orientations must agree on which side is "in front": sign-normalise so that the first
  // image's centre maps with a positive third coordinate.
  Eigen::Matrix3d forward = H;
  if ((forward * Eigen::Vector3d(0.5, 0.5, 1.0)).z() < 0) forward = -forward;
  Eigen::Matrix3d backward = forward.inverse();
  if ((backward * Eigen::Vector3d(0.5, 0.5, 1.0)).z() < 0) backward = -backward;
  return std::min(MappedInside(forward, grid), MappedInside(backward, grid));
}

VerificationResult VerifyPair(const ImageFeatures& first, const ImageFeatures& second, const Matcher& matcher,
                              const VerificationOptions& given) {
  VerificationOptions options = given;
  if (!options.min_weight) options.min_weight = matcher.CalibratedMinWeight();
  const std::vector<FeatureMatch> matches = matcher.Match(first, second);
  VerificationResult result = VerifyPair(first, second, matches, options);
  if (!options.guided_matching || result.num_inliers < static_cast<uint32_t>(options.guided_min_inliers) ||
      result.num_inliers < options.guided_min_inlier_ratio * result.num_matches || !result.F.allFinite() ||
      result.F.isZero()) {
    return result;
  }
  GuidedMatchingPrior prior;
  prior.F = result.F;
  prior.max_epipolar_error = options.max_epipolar_error;
  if (options.guided_distance_quantile > 0) {
    // No guided match may be less alike than most of the pair's first inliers.
    std::vector<float> distances;
    for (const auto& [i, j] : result.inliers) {
      distances.push_back((first.descriptors.row(i) - second.descriptors.row(j)).norm());
    }
    const size_t q = std::min(distances.size() - 1,
                              static_cast<size_t>(options.guided_distance_quantile * (distances.size() - 1) + 0.5));
    std::nth_element(distances.begin(), distances.begin() + q, distances.end());
    prior.max_descriptor_distance = std::max(1e-6f, distances[q]);
  }
  if (options.guided_window > 0) {
    prior.predicted = PredictFromInliers(first, second, result.inliers, options.guided_neighbours,
                                         options.guided_neighbour_radius * std::max(first.width, first.height));
    prior.max_prediction_error = options.guided_window * std::max(second.width, second.height);
  }
  const std::vector<FeatureMatch> guided = matcher.MatchGuided(first, second, prior);
  // The first inliers plus the guided matches between keypoints they leave free (one to one).
  std::vector<uint8_t> used1(first.size(), 0), used2(second.size(), 0);
  std::vector<std::pair<uint32_t, uint32_t>> inliers = result.inliers;
  for (const auto& [i, j] : inliers) used1[i] = used2[j] = 1;
  for (const FeatureMatch& m : guided) {
    if (used1[m.index1] || used2[m.index2]) continue;
    used1[m.index1] = used2[m.index2] = 1;
    inliers.emplace_back(m.index1, m.index2);
  }
  if (inliers.size() == result.inliers.size()) return result;
  VerificationResult densified = WeighInliers(first, second, std::move(inliers), result.num_matches, options);
  densified.F = result.F;
  densified.H = result.H;
  densified.guided = true;
  return densified;
}

}  // namespace g3ar
