#include "g3ar/features/matcher_registry.h"

#include <algorithm>
#include <map>
#include <mutex>

#include <fmt/format.h>

#include "g3ar/core/error.h"

namespace g3ar {
namespace {

std::mutex& RegistryMutex() {
  static std::mutex mutex;
  return mutex;
}

std::map<std::string, MatcherFactory>& Registry() {
  static std::map<std::string, MatcherFactory> registry;
  return registry;
}

}  // namespace

const std::vector<std::string>& KnownMatcherNames() {
  static const std::vector<std::string> names = {"sift", "aliked-lightglue", "disk-lightglue", "xfeat-lighterglue"};
  return names;
}

void MatcherStageOptions::Check() const {
  const std::vector<std::string>& known = KnownMatcherNames();
  G3AR_CHECK_ARG(std::find(known.begin(), known.end(), name) != known.end(), "unknown matcher '{}' (known: {})", name,
                 fmt::join(known, " | "));
  G3AR_CHECK_ARG(max_keypoints >= 16, "matcher.max_keypoints must be >= 16 (got {})", max_keypoints);
  G3AR_CHECK_ARG(max_image_size >= 64, "matcher.max_image_size must be >= 64 (got {})", max_image_size);
  G3AR_CHECK_ARG(device == "cpu" || device == "cuda" || device.rfind("cuda:", 0) == 0,
                 "matcher.device must be cpu, cuda or cuda:N (got '{}')", device);
}

void RegisterMatcher(const std::string& name, MatcherFactory factory) {
  G3AR_CHECK_ARG(static_cast<bool>(factory), "RegisterMatcher '{}': empty factory", name);
  G3AR_CHECK_ARG(name != "sift", "RegisterMatcher: 'sift' is built in");
  const std::lock_guard<std::mutex> lock(RegistryMutex());
  Registry()[name] = std::move(factory);
}

std::vector<std::string> RegisteredMatchers() {
  const std::lock_guard<std::mutex> lock(RegistryMutex());
  std::vector<std::string> names = {"sift"};
  for (const auto& [name, factory] : Registry()) names.push_back(name);
  return names;
}

namespace {

MatcherFactory FactoryFor(const MatcherStageOptions& options) {
  options.Check();
  MatcherFactory factory;
  {
    const std::lock_guard<std::mutex> lock(RegistryMutex());
    const auto it = Registry().find(options.name);
    if (it != Registry().end()) factory = it->second;
  }
  G3AR_CHECK_ARG(static_cast<bool>(factory),
                 "matcher '{}' is a learned matcher run from Python, and this process has none of that name "
                 "(available here: {}): `import g3ar` (python -m g3ar, a notebook) registers those its version has, "
                 "with their packages from pip install 'g3ar[learned]' (docs/graph.md, \"Learned matchers\")",
                 options.name, fmt::join(RegisteredMatchers(), ", "));
  return factory;
}

}  // namespace

void CheckMatcherAvailable(const MatcherStageOptions& options) {
  if (options.name != "sift") FactoryFor(options);
  options.Check();
}

std::shared_ptr<const Matcher> MakeMatcher(const MatcherStageOptions& options, const SiftMatcherOptions& sift) {
  options.Check();
  if (options.name == "sift") return std::make_shared<SiftMatcher>(sift);
  std::shared_ptr<const Matcher> matcher = FactoryFor(options)(options);
  G3AR_CHECK_ARG(matcher != nullptr, "matcher '{}': its factory made nothing", options.name);
  return matcher;
}

}  // namespace g3ar
