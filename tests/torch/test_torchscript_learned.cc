// Learned matchers and global descriptors from TorchScript (stand-in modules built here).
#include <catch2/catch.hpp>
#include <opencv2/imgcodecs.hpp>
#include <torch/script.h>

#include "g3ar/torch/torchscript_matcher.h"
#include "g3ar/torch/torchscript_retriever.h"
#include "test_utils.h"

using namespace g3ar;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

namespace {

// Keypoints every 8 pixels from (4, 4); descriptor (v, 1 - v, 1) of the grey value v there;
// match: each first keypoint with its most similar second one (offset by `shift`).
const char* kMatcher = R"(
def extract(self, image):
    H = image.size(2)
    W = image.size(3)
    ys = torch.arange(4, H, 8)
    xs = torch.arange(4, W, 8)
    gy = ys.unsqueeze(1).repeat(1, xs.size(0)).flatten()
    gx = xs.unsqueeze(0).repeat(ys.size(0), 1).flatten()
    values = image[0, 0][gy, gx]
    keypoints = torch.stack([gx.float(), gy.float()], 1)
    descriptors = torch.stack([values, 1.0 - values, torch.ones_like(values)], 1)
    return {"keypoints": keypoints, "descriptors": DESCRIPTORS}

def match(self, k0, d0, k1, d1, s0, s1):
    j = torch.mm(d0, d1.t()).argmax(1)
    i = torch.arange(d0.size(0))
    return torch.stack([i, j + SHIFT], 1)
)";

fs::path SaveMatcher(const fs::path& path, const std::string& descriptors = "descriptors", int shift = 0,
                     bool with_match = true) {
  torch::jit::Module module("stub_matcher");
  module.register_attribute("g3ar_contract", c10::IntType::get(), int64_t{1});
  module.register_attribute("g3ar_name", c10::StringType::get(), std::string("grid"));
  module.register_attribute("g3ar_max_image_size", c10::IntType::get(), int64_t{32});
  module.register_attribute("g3ar_channels", c10::IntType::get(), int64_t{1});
  module.register_attribute("g3ar_min_weight", c10::FloatType::get(), 42.0);
  std::string source = kMatcher;
  source.replace(source.find("DESCRIPTORS"), 11, descriptors);
  source.replace(source.find("SHIFT"), 5, std::to_string(shift));
  if (!with_match) source = source.substr(0, source.find("def match"));
  module.define(source);
  module.save(path.string());
  return path;
}

}  // namespace

TEST_CASE("a TorchScript matcher extracts, maps keypoints to original pixels and matches") {
  const fs::path dir = testing::FreshTempDir("torch_matcher");
  cv::Mat gradient(48, 64, CV_8UC1);
  for (int y = 0; y < 48; ++y) {
    for (int x = 0; x < 64; ++x) gradient.at<uint8_t>(y, x) = static_cast<uint8_t>(4 * x);
  }
  REQUIRE(cv::imwrite((dir / "a.png").string(), gradient));
  const TorchScriptMatcher matcher(SaveMatcher(dir / "m.pt"));
  REQUIRE(matcher.CalibratedMinWeight() == 42.0);
  const ImageFeatures f = matcher.Extract(dir / "a.png");
  REQUIRE(f.width == 64);
  REQUIRE(f.height == 48);
  REQUIRE(f.size() == 4 * 3);  // 32 x 24 after resizing: x 4, 12, 20, 28; y 4, 12, 20
  // Model pixel 4 at scale 0.5 is original (4 + 0.5) / 0.5 - 0.5 = 8.5.
  REQUIRE(f.keypoints(0, 0) == Approx(8.5f));
  REQUIRE(f.keypoints(0, 1) == Approx(8.5f));
  REQUIRE(f.keypoints(1, 0) == Approx(24.5f));
  REQUIRE((f.descriptors.rowwise().norm().array() - 1.0f).abs().maxCoeff() < 1e-5f);
  const std::vector<FeatureMatch> matches = matcher.Match(f, f);
  REQUIRE(matches.size() == f.size());
  for (const FeatureMatch& m : matches) {
    // Same column, same grey value: the best is the first keypoint of that column.
    REQUIRE(m.index2 % 4 == m.index1 % 4);
  }
  // Stored features are keyed by the model file.
  const TorchScriptMatcher other(SaveMatcher(dir / "other.pt", "descriptors * 2.0"));
  REQUIRE(other.Key() != matcher.Key());
  REQUIRE(other.Key().rfind("ts-grid-32px", 0) == 0);
  // Contract violations are named.
  REQUIRE_THROWS_WITH(TorchScriptMatcher(SaveMatcher(dir / "nomatch.pt", "descriptors", 0, false)),
                      Contains("has no method 'match'"));
  REQUIRE_THROWS_WITH(TorchScriptMatcher(SaveMatcher(dir / "shape.pt", "descriptors[:3]")).Extract(dir / "a.png"),
                      Contains("'descriptors' has shape [3, 3], expected [12, D]"));
  REQUIRE_THROWS_WITH(TorchScriptMatcher(SaveMatcher(dir / "nan.pt", "descriptors * float('nan')")).Extract(dir / "a.png"),
                      Contains("NaN"));
  REQUIRE_THROWS_WITH(TorchScriptMatcher(SaveMatcher(dir / "range.pt", "descriptors", 100)).Match(f, f),
                      Contains("outside the keypoints"));
  REQUIRE_THROWS_WITH(matcher.Extract(dir / "absent.png"), Contains("cannot read image"));
}

TEST_CASE("a TorchScript global descriptor retrieves the most alike images first") {
  const fs::path dir = testing::FreshTempDir("torch_retriever");
  fs::create_directories(dir / "images" / "f");
  // Two reddish and two bluish images.
  const std::vector<cv::Scalar> colours = {{20, 30, 220}, {230, 40, 20}, {30, 20, 200}, {210, 30, 40}};  // BGR
  for (size_t k = 0; k < colours.size(); ++k) {
    REQUIRE(cv::imwrite((dir / "images" / "f" / (std::to_string(k) + ".png")).string(),
                        cv::Mat(24, 32, CV_8UC3, colours[k])));
  }
  const ImageCollection images = ImageCollection::FromFolders(dir / "images");
  torch::jit::Module module("stub_vpr");
  module.register_attribute("g3ar_contract", c10::IntType::get(), int64_t{1});
  module.register_attribute("g3ar_name", c10::StringType::get(), std::string("mean-colour"));
  module.register_attribute("g3ar_image_size", c10::IntType::get(), int64_t{16});
  module.define("def forward(self, image):\n    return image.mean(dim=[2, 3])\n");
  module.save((dir / "vpr.pt").string());
  const TorchScriptRetriever retriever(dir / "vpr.pt");
  const auto lists = retriever.Retrieve(images, 3, 0);
  REQUIRE(lists.size() == 4);
  REQUIRE(lists[0][0].image_id == 2);  // red with red
  REQUIRE(lists[1][0].image_id == 3);  // blue with blue
  REQUIRE(lists[0].size() == 3);
  REQUIRE(lists[0][0].score > lists[0][1].score);
  torch::jit::Module bad("bad_vpr");
  bad.register_attribute("g3ar_contract", c10::IntType::get(), int64_t{1});
  bad.register_attribute("g3ar_name", c10::StringType::get(), std::string("bad"));
  bad.register_attribute("g3ar_image_size", c10::IntType::get(), int64_t{16});
  bad.define("def forward(self, image):\n    return image\n");
  bad.save((dir / "bad.pt").string());
  REQUIRE_THROWS_WITH(TorchScriptRetriever(dir / "bad.pt").Retrieve(images, 2, 0), Contains("expected [D] or [1, D]"));
}
