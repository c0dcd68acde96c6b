// Matchers by name: sift built in, learned ones from registered factories (Python registers
// them on `import g3ar`), clear errors for unknown names, unregistered learned ones and bad
// options; the pipeline's options carry the choice through JSON and refuse what cannot be built.
#include <catch2/catch.hpp>
#include <fmt/format.h>

#include "g3ar/features/matcher_registry.h"
#include "g3ar/pipeline/pipeline.h"
#include "g3ar/pipeline/pipeline_options.h"
#include "test_utils.h"

using namespace g3ar;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

namespace {

// A stand-in for a learned matcher: SIFT under another key, remembering its options.
class NamedMatcher : public SiftMatcher {
 public:
  explicit NamedMatcher(MatcherStageOptions options) : options_(std::move(options)) {}
  std::string Key() const override { return fmt::format("{}:k{}", options_.name, options_.max_keypoints); }
  double CalibratedMinWeight() const override { return 123.0; }

 private:
  MatcherStageOptions options_;
};

}  // namespace

TEST_CASE("matchers by name: sift built in, learned ones registered, errors that say what to do") {
  MatcherStageOptions options;
  REQUIRE(options.name == "sift");
  SiftMatcherOptions sift;
  sift.max_features = 1024;
  const std::shared_ptr<const Matcher> built_in = MakeMatcher(options, sift);
  REQUIRE(built_in->Key() == SiftMatcher(sift).Key());
  REQUIRE(built_in->CalibratedMinWeight() == SiftMatcher(sift).CalibratedMinWeight());

  options.name = "orb";
  REQUIRE_THROWS_WITH(MakeMatcher(options, sift), Contains("unknown matcher 'orb'") && Contains("xfeat-lighterglue"));
  options.name = "disk-lightglue";  // known, but nothing registered it in this process
  REQUIRE_THROWS_WITH(MakeMatcher(options, sift), Contains("learned matcher run from Python"));
  REQUIRE_THROWS_WITH(CheckMatcherAvailable(options), Contains("python -m g3ar"));

  RegisterMatcher("disk-lightglue", [](const MatcherStageOptions& o) { return std::make_shared<NamedMatcher>(o); });
  options.max_keypoints = 777;
  CheckMatcherAvailable(options);
  const std::shared_ptr<const Matcher> learned = MakeMatcher(options, sift);
  REQUIRE(learned->Key() == "disk-lightglue:k777");
  REQUIRE(learned->CalibratedMinWeight() == 123.0);
  const std::vector<std::string> registered = RegisteredMatchers();
  REQUIRE(std::find(registered.begin(), registered.end(), "disk-lightglue") != registered.end());
  REQUIRE_THROWS_WITH(RegisterMatcher("sift", [](const MatcherStageOptions& o) { return std::make_shared<NamedMatcher>(o); }),
                      Contains("built in"));
  RegisterMatcher("aliked-lightglue", [](const MatcherStageOptions&) { return std::shared_ptr<const Matcher>(); });
  options.name = "aliked-lightglue";
  REQUIRE_THROWS_WITH(MakeMatcher(options, sift), Contains("made nothing"));

  options = MatcherStageOptions();
  options.max_keypoints = 3;
  REQUIRE_THROWS_WITH(options.Check(), Contains("max_keypoints"));
  options = MatcherStageOptions();
  options.device = "tpu";
  REQUIRE_THROWS_WITH(options.Check(), Contains("cpu, cuda or cuda:N"));
  options.device = "cuda:1";
  options.Check();
}

TEST_CASE("the pipeline's matcher options round-trip, and an unavailable matcher is refused before any work") {
  PipelineOptions options = PipelineOptions::Preset("fast");
  options.matcher.name = "xfeat-lighterglue";
  options.matcher.max_keypoints = 1500;
  options.matcher.max_image_size = 800;
  options.matcher.device = "cuda:0";
  options.matcher.half = true;
  options.matcher.turn_images = true;
  const PipelineOptions back = PipelineOptions::FromJson(options.ToJson());
  REQUIRE(back.ToJson() == options.ToJson());
  REQUIRE(back.matcher.name == "xfeat-lighterglue");
  REQUIRE(back.matcher.max_keypoints == 1500);
  REQUIRE(back.matcher.max_image_size == 800);
  REQUIRE(back.matcher.device == "cuda:0");
  REQUIRE(back.matcher.half);
  REQUIRE(back.matcher.turn_images);
  const PipelineOptions defaults = PipelineOptions::FromJson(R"({"matcher": {"name": "sift"}})");
  REQUIRE(defaults.matcher.max_keypoints == 2048);
  REQUIRE_FALSE(defaults.matcher.turn_images);  // off unless asked for (an older workspace's options too)
  REQUIRE_THROWS_WITH(PipelineOptions::FromJson(R"({"matcher": {"name": "surf"}})"), Contains("unknown matcher 'surf'"));

  // Nothing registered xfeat-lighterglue in this process: refused when the workspace is bound.
  const fs::path dataset = testing::FreshTempDir("matcher_dataset");
  fs::create_directories(dataset / "images");
  const fs::path workspace = testing::FreshTempDir("matcher_ws");
  REQUIRE_THROWS_WITH(Pipeline(workspace, dataset, options), Contains("learned matcher run from Python"));
  REQUIRE_FALSE(fs::exists(workspace / "workspace.json"));
}
