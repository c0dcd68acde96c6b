#include <algorithm>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <limits>

#include <fmt/format.h>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "g3ar/core/error.h"
#include "g3ar/core/image_metadata.h"
#include "g3ar/features/sift_matcher.h"
#include "nearest_neighbours.h"

namespace g3ar {

void SiftMatcherOptions::Check() const {
  G3AR_CHECK_ARG(max_image_size >= 64, "SiftMatcherOptions.max_image_size must be >= 64, got {}",
                 max_image_size);
  G3AR_CHECK_ARG(max_features >= 8, "SiftMatcherOptions.max_features must be >= 8, got {}",
                 max_features);
  G3AR_CHECK_ARG(contrast_threshold > 0, "SiftMatcherOptions.contrast_threshold must be > 0, got {}",
                 contrast_threshold);
  G3AR_CHECK_ARG(ratio > 0 && ratio <= 1, "SiftMatcherOptions.ratio must be in (0, 1], got {}", ratio);
  G3AR_CHECK_ARG(guided_ratio > 0 && guided_ratio <= 1, "SiftMatcherOptions.guided_ratio must be in (0, 1], got {}",
                 guided_ratio);
  G3AR_CHECK_ARG(first_octave == -1 || first_octave == 0, "SiftMatcherOptions.first_octave must be -1 or 0, got {}",
                 first_octave);
}

SiftMatcher::SiftMatcher(const SiftMatcherOptions& options) : options_(options) { options_.Check(); }

std::string SiftMatcher::Key() const {
  // "-v2": keypoints without OpenCV's quarter-pixel shift (below); features stored before it
  // have no suffix and are extracted again. "-rd": reduced JPEG decoding.
  return fmt::format("sift-{}px-{}f-c{}-{}{}{}{}-v2", options_.max_image_size, options_.max_features,
                     options_.contrast_threshold, options_.root_sift ? "root" : "l2",
                     options_.first_octave == 0 ? "-o0" : "", options_.coarsest_levels ? "-coarse" : "",
                     options_.reduced_decode ? "-rd" : "");
}

double SiftMatcher::CalibratedMinWeight() const {
  return kSiftMinWeight * std::min(1.0, static_cast<double>(options_.max_features) / kSiftCalibrationFeatures);
}

namespace {

// Where OpenCV's SIFT puts a keypoint, right of and below the point it found (its pixels).
constexpr double kOpenCvSiftShift = 0.25;

// The DoG level of an OpenCV SIFT keypoint, larger when coarser: its octave (the low byte, signed:
// -1 for the doubled image) and the layer within it (the second byte).
int ScaleLevel(const cv::KeyPoint& keypoint) {
  const int octave = static_cast<int8_t>(keypoint.octave & 0xFF);
  const int layer = (keypoint.octave >> 8) & 0xFF;
  return octave * 256 + layer;
}

// COLMAP's selection: whole scale levels from the coarsest down while they fit in max_features,
// then the strongest responses of the level that does not fit whole.
std::vector<cv::KeyPoint> CoarsestLevels(std::vector<cv::KeyPoint> keypoints, int max_features) {
  if (keypoints.size() <= static_cast<size_t>(max_features)) return keypoints;
  std::stable_sort(keypoints.begin(), keypoints.end(), [](const cv::KeyPoint& a, const cv::KeyPoint& b) {
    const int la = ScaleLevel(a), lb = ScaleLevel(b);
    return la != lb ? la > lb : a.response > b.response;
  });
  keypoints.resize(static_cast<size_t>(max_features));
  return keypoints;
}

// With the full image's size from its header: a JPEG whose detector scale is <= 1/2 decoded at
// 1/f (f = 8, 4 or 2, the largest with scale x f <= 1) into *gray, the full size (orientation
// applied) in *width, *height; returns f, or 1 (nothing decoded) when no reduction applies, the
// file is not a JPEG, or the decoded size is not the header's reduced (then a full decode).
template <typename Scale>
int ReducedDecodeFactor(const std::filesystem::path& path, const Scale& detector_scale, cv::Mat* gray, int* width,
                        int* height) {
  {
    std::ifstream file(path, std::ios::binary);
    unsigned char magic[3] = {0, 0, 0};
    if (!file.read(reinterpret_cast<char*>(magic), 3) || magic[0] != 0xFF || magic[1] != 0xD8 || magic[2] != 0xFF) {
      return 1;
    }
  }
  ImageMetadata metadata;
  try {
    metadata = ReadImageMetadata(path);
  } catch (const std::exception&) {
    return 1;  // the full decode says what is wrong
  }
  const int w = metadata.width, h = metadata.height;
  if (w <= 0 || h <= 0) return 1;
  const double scale = detector_scale(w, h);  // the same either way round (longer side)
  int factor = 1;
  for (int f : {8, 4, 2}) {
    if (scale * f <= 1.0) {
      factor = f;
      break;
    }
  }
  if (factor == 1) return 1;
  const int flag = factor == 8 ? cv::IMREAD_REDUCED_GRAYSCALE_8
                   : factor == 4 ? cv::IMREAD_REDUCED_GRAYSCALE_4
                                 : cv::IMREAD_REDUCED_GRAYSCALE_2;
  cv::Mat reduced = cv::imread(path.string(), flag);
  const auto up = [&](int size) { return (size + factor - 1) / factor; };  // libjpeg's reduced size
  if (reduced.cols == up(w) && reduced.rows == up(h)) {
    *width = w;
    *height = h;
  } else if (reduced.cols == up(h) && reduced.rows == up(w)) {  // EXIF orientation turned it
    *width = h;
    *height = w;
  } else {
    return 1;
  }
  *gray = std::move(reduced);
  return factor;
}

}  // namespace

ImageFeatures SiftMatcher::Extract(const std::filesystem::path& image_path) const {
  if (!std::filesystem::is_regular_file(image_path)) {
    G3AR_THROW_RUNTIME("cannot read image {}: no such file", image_path.string());
  }
  // The detector's scale of the full image: max_image_size on the longer side; first octave 0,
  // half of that, which OpenCV's doubled first octave brings back.
  const auto detector_scale = [&](int width, int height) {
    return std::min(1.0, static_cast<double>(options_.max_image_size) / std::max(width, height)) *
           (options_.first_octave == 0 ? 0.5 : 1.0);
  };
  cv::Mat gray;
  int width = 0, height = 0;  // of the full image as decoded (EXIF orientation applied)
  int factor = 1;             // the decode's reduction
  if (options_.reduced_decode) factor = ReducedDecodeFactor(image_path, detector_scale, &gray, &width, &height);
  if (factor == 1) {
    gray = cv::imread(image_path.string(), cv::IMREAD_GRAYSCALE);
    width = gray.cols;
    height = gray.rows;
  }
  if (gray.empty()) {
    G3AR_THROW_RUNTIME("cannot read image {} (missing, or not a decodable image)", image_path.string());
  }
  ImageFeatures features;
  features.width = width;
  features.height = height;
  const double scale = detector_scale(width, height);
  // The decoded pixel j is the full image's f j + (f - 1) / 2, the integer-centre rule at 1 / f,
  // so the rest of the way is a resize by scale x f and the keypoints map back by `scale` alone.
  const double rest = scale * factor;
  cv::Mat resized = gray;
  if (rest < 1.0) cv::resize(gray, resized, cv::Size(), rest, rest, cv::INTER_AREA);
  std::vector<cv::KeyPoint> keypoints;
  cv::Mat descriptors;
  if (options_.coarsest_levels) {
    const cv::Ptr<cv::SIFT> sift = cv::SIFT::create(0, 3, options_.contrast_threshold);
    sift->detect(resized, keypoints);
    keypoints = CoarsestLevels(std::move(keypoints), options_.max_features);
    sift->compute(resized, keypoints, descriptors);
  } else {
    cv::SIFT::create(options_.max_features, 3, options_.contrast_threshold)
        ->detectAndCompute(resized, cv::noArray(), keypoints, descriptors);
  }
  const Eigen::Index n = static_cast<Eigen::Index>(keypoints.size());
  features.keypoints.resize(n, 2);
  features.scales.resize(n);
  features.descriptors.resize(n, descriptors.cols);
  for (Eigen::Index k = 0; k < n; ++k) {
    // OpenCV doubles the image for its first octave (INTER_LINEAR: doubled pixel k is input
    // pixel k / 2 - 0.25) but halves the keypoints found there, and the coarser octaves keep
    // every second pixel of it, so every keypoint comes out kOpenCvSiftShift = 0.25 pixels right
    // of and below where it is. Then the resized pixel centres map back with the integer-centre
    // rule x = (x' + 0.5) / s - 0.5.
    features.keypoints(k, 0) = static_cast<float>((keypoints[k].pt.x - kOpenCvSiftShift + 0.5) / scale - 0.5);
    features.keypoints(k, 1) = static_cast<float>((keypoints[k].pt.y - kOpenCvSiftShift + 0.5) / scale - 0.5);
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

namespace {

std::vector<FeatureMatch> RatioAndMutual(const internal::NearestTwo& nearest, double ratio, bool mutual,
                                         double max_distance = 0) {
  const float max_squared = max_distance > 0 ? static_cast<float>(max_distance * max_distance) : 4.0f;
  std::vector<FeatureMatch> matches;
  const float ratio_squared = static_cast<float>(ratio * ratio);
  for (size_t i = 0; i < nearest.best_j.size(); ++i) {
    const int32_t j = nearest.best_j[i];
    if (j < 0) continue;
    const float d_best = std::max(0.0f, 2.0f - 2.0f * nearest.best[i]);
    // No second candidate (possible under an epipolar constraint): the farthest possible one.
    const float d_second = nearest.second[i] < -1.0f ? 4.0f : std::max(0.0f, 2.0f - 2.0f * nearest.second[i]);
    if (d_best >= ratio_squared * d_second || d_best > max_squared) continue;
    if (mutual && nearest.best_i[j] != static_cast<int32_t>(i)) continue;
    matches.push_back({static_cast<uint32_t>(i), static_cast<uint32_t>(j), std::sqrt(d_best)});
  }
  return matches;
}

}  // namespace

std::vector<FeatureMatch> MatchDescriptors(const DescriptorMatrix& first, const DescriptorMatrix& second,
                                           double ratio, bool mutual) {
  if (first.rows() < 2 || second.rows() < 2) return {};
  G3AR_CHECK_ARG(first.cols() == second.cols(), "descriptor sizes differ: {} and {}", first.cols(),
                 second.cols());
  return RatioAndMutual(internal::FindNearestTwo(first, second), ratio, mutual);
}

std::vector<FeatureMatch> MatchDescriptorsGuided(const ImageFeatures& first, const ImageFeatures& second,
                                                 const GuidedMatchingPrior& prior, double ratio, bool mutual) {
  if (first.size() < 1 || second.size() < 1) return {};
  G3AR_CHECK_ARG(first.descriptors.cols() == second.descriptors.cols(), "descriptor sizes differ: {} and {}",
                 first.descriptors.cols(), second.descriptors.cols());
  internal::EpipolarGuide guide{prior.F, prior.max_epipolar_error, &first.keypoints, &second.keypoints};
  if (prior.predicted.rows() > 0) {
    G3AR_CHECK_ARG(prior.predicted.rows() == first.keypoints.rows(),
                   "guided matching: {} predicted positions for {} keypoints", prior.predicted.rows(), first.size());
    guide.predicted = &prior.predicted;
    guide.max_prediction_error = prior.max_prediction_error;
  }
  return RatioAndMutual(internal::FindNearestTwoGuided(first.descriptors, second.descriptors, guide), ratio, mutual,
                        prior.max_descriptor_distance);
}

double SampsonError(const Eigen::Matrix3d& F, const Eigen::Vector2d& x1, const Eigen::Vector2d& x2) {
  const Eigen::Vector3d p1(x1.x(), x1.y(), 1.0), p2(x2.x(), x2.y(), 1.0);
  const Eigen::Vector3d l2 = F * p1, l1 = F.transpose() * p2;
  const double denominator = l2.head<2>().squaredNorm() + l1.head<2>().squaredNorm();
  return denominator > 0 ? std::abs(p2.dot(l2)) / std::sqrt(denominator) : std::numeric_limits<double>::infinity();
}

bool Admits(const GuidedMatchingPrior& prior, uint32_t i, const Eigen::Vector2d& x1, const Eigen::Vector2d& x2) {
  if (!(SampsonError(prior.F, x1, x2) <= prior.max_epipolar_error)) return false;  // NaN: no
  if (prior.predicted.rows() == 0) return true;
  G3AR_CHECK_ARG(i < prior.predicted.rows(), "guided matching: no predicted position for keypoint {}", i);
  return (prior.predicted.row(i).transpose().cast<double>() - x2).norm() <= prior.max_prediction_error;  // NaN: no
}

ImageFeatures Matcher::ExtractTurned(const std::filesystem::path& image_path, double /*turn_deg*/) const {
  return Extract(image_path);
}

std::vector<FeatureMatch> Matcher::MatchGuided(const ImageFeatures& first, const ImageFeatures& second,
                                               const GuidedMatchingPrior& prior) const {
  std::vector<FeatureMatch> matches = Match(first, second);
  const auto rejected = [&](const FeatureMatch& m) {
    return !Admits(prior, m.index1, first.keypoints.row(m.index1).transpose().cast<double>(),
                   second.keypoints.row(m.index2).transpose().cast<double>());
  };
  matches.erase(std::remove_if(matches.begin(), matches.end(), rejected), matches.end());
  return matches;
}

std::vector<FeatureMatch> SiftMatcher::MatchGuided(const ImageFeatures& first, const ImageFeatures& second,
                                                   const GuidedMatchingPrior& prior) const {
  return MatchDescriptorsGuided(first, second, prior, options_.guided_ratio, options_.mutual);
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
