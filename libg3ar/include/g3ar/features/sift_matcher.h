// The classical matcher: OpenCV SIFT (RootSIFT), ratio test, mutual nearest neighbours, descriptor
// distances from one matrix product (MatchDescriptors). Needs no weights.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "g3ar/features/matcher.h"

namespace g3ar {

// tau for SiftMatcher, calibrated on synthetic ground truth (docs/graph.md): SIFT finds far
// fewer correct matches than LightGlue, so its w_ij are about ten times smaller; views without
// overlap stay below 3 and 95% of the pairs with >= 30% overlap reach 20.
// It was measured at the default 4,096 features; w scales with the number of features, and
// SiftMatcher scales it with max_features (3.75 at 1,024, as measured on `large`).
constexpr double kSiftMinWeight = 15.0;
constexpr int kSiftCalibrationFeatures = 4096;

struct SiftMatcherOptions {
  int max_image_size = 1600;  // longer side the image is resized to before extraction
  int max_features = 4096;    // keypoints kept per image (coarsest_levels: which); tau scales with it below 4096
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
  // Which max_features keypoints are kept: true, COLMAP's rule: whole scale levels from the
  // coarsest down until max_features is reached (the last level by response), so the budget
  // goes to the scales other views see again rather than to the highest contrast; false, the
  // strongest DoG responses (OpenCV's rule). Paper preset, classical backbone, against the COLMAP
  // references: brighton_beach 0.141 -> 0.096 m ATE (18 / 18, one chunk instead of 13);
  // odm_seneca 0.1645 -> 0.1448 m, 165 -> 166 of 167 registered (docs/graph.md).
  bool coarsest_levels = true;
  // A JPEG the detector sees at half its size or less is decoded at 1/2, 1/4 or 1/8 (libjpeg's
  // DCT scaling, OpenCV's IMREAD_REDUCED_*: the largest factor that keeps at least the
  // detector's size), then resized the rest of the way: the decode and the resize of full-size
  // pixels are skipped. false: a full decode, then INTER_AREA.
  bool reduced_decode = true;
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

}  // namespace g3ar
