// Learned matchers and global descriptors from TorchScript files (the same plug-in route as the
// TorchScript backbone; docs/backbones.md, "Learned matching and retrieval"), behind the Matcher
// and Retriever interfaces, so an ALIKED + LightGlue style pair or an UltraVPR / NetVLAD style
// descriptor replaces SIFT and VLAD without other changes. Built with G3AR_WITH_TORCH only.
//
// Matcher module: attributes g3ar_contract (1), g3ar_name, g3ar_max_image_size (int),
// g3ar_channels (1: grey, 3: RGB), optional g3ar_min_weight (float: its calibrated tau, default
// the paper's 200); methods
//   extract(image: Tensor[1, C, H, W] in [0, 1]) -> Dict: keypoints [N, 2] (pixels of the given
//     image, first pixel centre at 0), descriptors [N, D]
//   match(keypoints0 [N0, 2], descriptors0 [N0, D], keypoints1, descriptors1, size0 [2], size1 [2]
//     (width, height), all in original pixels) -> Tensor[M, 2] int64 index pairs
#pragma once

#include <filesystem>
#include <memory>
#include <string>

#include "g3ar/features/matcher.h"

namespace g3ar {

class TorchScriptMatcher : public Matcher {
 public:
  // Throws std::runtime_error when the file cannot be loaded, std::invalid_argument naming a
  // missing contract attribute or method.
  explicit TorchScriptMatcher(const std::filesystem::path& model_path, const std::string& device = "cpu");
  ~TorchScriptMatcher() override;
  std::string Key() const override;
  double CalibratedMinWeight() const override;
  ImageFeatures Extract(const std::filesystem::path& image_path) const override;
  std::vector<FeatureMatch> Match(const ImageFeatures& first, const ImageFeatures& second) const override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace g3ar
