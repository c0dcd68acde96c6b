#include <algorithm>
#include <cmath>
#include <limits>

#include <fmt/format.h>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "g3ar/core/error.h"
#include "g3ar/features/matcher.h"
#include "descriptor_products.h"

namespace g3ar {

void SiftMatcherOptions::Check() const {
  G3AR_CHECK_ARG(max_image_size >= 64, "SiftMatcherOptions.max_image_size must be >= 64, got {}",
                 max_image_size);
  G3AR_CHECK_ARG(max_features >= 8, "SiftMatcherOptions.max_features must be >= 8, got {}",
                 max_features);
  G3AR_CHECK_ARG(contrast_threshold > 0, "SiftMatcherOptions.contrast_threshold must be > 0, got {}",
                 contrast_threshold);
  G3AR_CHECK_ARG(ratio > 0 && ratio <= 1, "SiftMatcherOptions.ratio must be in (0, 1], got {}", ratio);
}

SiftMatcher::SiftMatcher(const SiftMatcherOptions& options) : options_(options) { options_.Check(); }

std::string SiftMatcher::Key() const {
  return fmt::format("sift-{}px-{}f-c{}-{}", options_.max_image_size, options_.max_features,
                     options_.contrast_threshold, options_.root_sift ? "root" : "l2");
}

ImageFeatures SiftMatcher::Extract(const std::filesystem::path& image_path) const {
  if (!std::filesystem::is_regular_file(image_path)) {
    G3AR_THROW_RUNTIME("cannot read image {}: no such file", image_path.string());
  }
  const cv::Mat gray = cv::imread(image_path.string(), cv::IMREAD_GRAYSCALE);
  if (gray.empty()) {
    G3AR_THROW_RUNTIME("cannot read image {} (missing, or not a decodable image)", image_path.string());
  }
  ImageFeatures features;
  features.width = gray.cols;
  features.height = gray.rows;
  const double scale =
      std::min(1.0, static_cast<double>(options_.max_image_size) / std::max(gray.cols, gray.rows));
  cv::Mat resized = gray;
  if (scale < 1.0) cv::resize(gray, resized, cv::Size(), scale, scale, cv::INTER_AREA);
  std::vector<cv::KeyPoint> keypoints;
  cv::Mat descriptors;
  cv::SIFT::create(options_.max_features, 3, options_.contrast_threshold)->detectAndCompute(resized, cv::noArray(), keypoints, descriptors);
  const Eigen::Index n = static_cast<Eigen::Index>(keypoints.size());
  features.keypoints.resize(n, 2);
  features.scales.resize(n);
  features.descriptors.resize(n, descriptors.cols);
  for (Eigen::Index k = 0; k < n; ++k) {
    // Resized pixel centres map back with the integer-centre rule x = (x' + 0.5) / s - 0.5.
    features.keypoints(k, 0) = static_cast<float>((keypoints[k].pt.x + 0.5) / scale - 0.5);
    features.keypoints(k, 1) = static_cast<float>((keypoints[k].pt.y + 0.5) / scale - 0.5);
    features.scales[k] = static_cast<float>(keypoints[k].size / scale);
    Eigen::Map<const Eigen::RowVectorXf> row(descriptors.ptr<float>(static_cast<int>(k)), descriptors.cols);
    Eigen::RowVectorXf d = row;
    if (options_.root_sift) {
      const float l1 = d.cwiseAbs().sum();
      d = (d / std::max(l1, 1e-12f)).cwiseAbs().cwiseSqrt();  // unit L2 norm by construction
    } else {
      d /= std::max(d.norm(), 1e-12f);
    }
    features.descriptors.row(k) = d;
  }
  return features;
}

std::vector<FeatureMatch> SiftMatcher::Match(const ImageFeatures& first, const ImageFeatures& second) const {
  return MatchDescriptors(first.descriptors, second.descriptors, options_.ratio, options_.mutual);
}

std::vector<FeatureMatch> MatchDescriptors(
    const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>& first,
    const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>& second,
    double ratio, bool mutual) {
  std::vector<FeatureMatch> matches;
  if (first.rows() < 2 || second.rows() < 2) return matches;
  G3AR_CHECK_ARG(first.cols() == second.cols(), "descriptor sizes differ: {} and {}", first.cols(),
                 second.cols());
  // Column i of `similarity` holds a.b for first-image descriptor i against every second-image
  // descriptor: contiguous, so one pass finds each i's two best and each j's best.
  const Eigen::MatrixXf similarity = internal::DescriptorSimilarity(second, first);  // n2 x n1
  const Eigen::Index n2 = similarity.rows(), n1 = similarity.cols();
  std::vector<float> best_for_second(n2, -2.0f);
  std::vector<Eigen::Index> best_of_second(n2, -1);
  std::vector<Eigen::Index> best_j(n1, 0);
  std::vector<float> best(n1, -2.0f), second_best(n1, -2.0f);
  for (Eigen::Index i = 0; i < n1; ++i) {
    const float* column = similarity.col(i).data();
    float b = -2.0f, sb = -2.0f;
    Eigen::Index bj = 0;
    for (Eigen::Index j = 0; j < n2; ++j) {
      const float s = column[j];
      if (s > sb) {
        if (s > b) {
          sb = b;
          b = s;
          bj = j;
        } else {
          sb = s;
        }
      }
      if (s > best_for_second[j]) {
        best_for_second[j] = s;
        best_of_second[j] = i;
      }
    }
    best[i] = b;
    second_best[i] = sb;
    best_j[i] = bj;
  }
  const float ratio_squared = static_cast<float>(ratio * ratio);
  for (Eigen::Index i = 0; i < n1; ++i) {
    const float d_best = std::max(0.0f, 2.0f - 2.0f * best[i]);
    const float d_second = std::max(0.0f, 2.0f - 2.0f * second_best[i]);
    if (d_best >= ratio_squared * d_second) continue;
    if (mutual && best_of_second[best_j[i]] != i) continue;
    matches.push_back({static_cast<uint32_t>(i), static_cast<uint32_t>(best_j[i]), std::sqrt(d_best)});
  }
  return matches;
}

namespace internal {

Eigen::MatrixXf DescriptorSimilarity(const DescriptorMatrix& second, const DescriptorMatrix& first) {
#if defined(__x86_64__)
  static const bool avx2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
#else
  constexpr bool avx2 = false;
#endif
  if (!avx2) return second * first.transpose();
  Eigen::MatrixXf result(second.rows(), first.rows());
  DescriptorSimilarityAvx2(second.data(), static_cast<int>(second.rows()), first.data(),
                           static_cast<int>(first.rows()), static_cast<int>(first.cols()), result.data());
  return result;
}

}  // namespace internal
}  // namespace g3ar
