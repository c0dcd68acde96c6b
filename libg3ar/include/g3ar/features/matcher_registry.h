// Matchers by name (MatcherStageOptions::name): `sift` (sift_matcher.h) is built here; the learned
// ones (ALIKED / DISK + LightGlue, XFeat + LighterGlue: docs/graph.md, "Learned matchers") are
// networks run from Python, whose package registers a factory for each when `import g3ar` runs
// (g3ar.matchers), so every process that imports g3ar (a notebook, `python -m g3ar`, a Ray
// worker) builds them from the options alone. The native `g3ar` knows `sift` only and names the
// others' route in its error.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "g3ar/features/matcher.h"
#include "g3ar/features/sift_matcher.h"

namespace g3ar {

struct MatcherStageOptions {
  // sift | aliked-lightglue | disk-lightglue | xfeat-lighterglue
  std::string name = "sift";
  // The learned matchers: keypoints per image (the strongest), the longest image side the
  // network sees (images are resized to it, keypoints mapped back to original pixels), and
  // where it runs (cpu | cuda | cuda:N; half: float16 on CUDA).
  int max_keypoints = 2048;
  int max_image_size = 1024;
  std::string device = "cpu";
  bool half = false;
  // The learned matchers (not rotation invariant): turn each image by its heading (the yaw of its
  // metadata) before detection, so photos taken flying opposite ways match (docs/graph.md,
  // "Turning each photo to its heading"). Off by default: a recorded yaw can flip while the
  // photo does not turn (a multirotor flying strips backwards: brighton_beach), and turning then
  // separates photos that matched. Images without a heading are not turned. SIFT never needs it.
  bool turn_images = false;
  void Check() const;
};

// The names the options accept (whether or not this process has registered them).
const std::vector<std::string>& KnownMatcherNames();

using MatcherFactory = std::function<std::shared_ptr<const Matcher>(const MatcherStageOptions& options)>;
// Makes `name` buildable (replacing an earlier factory of that name).
void RegisterMatcher(const std::string& name, MatcherFactory factory);
std::vector<std::string> RegisteredMatchers();

// The matcher `options` names: SIFT with `sift` options, or a registered factory's. Throws
// std::invalid_argument for an unknown name, and for a known learned one this process has no
// factory for (saying how to get one).
// Throws what MakeMatcher would for `options` without building the matcher.
void CheckMatcherAvailable(const MatcherStageOptions& options);
std::shared_ptr<const Matcher> MakeMatcher(const MatcherStageOptions& options, const SiftMatcherOptions& sift);

}  // namespace g3ar
