// The TorchScript backbone on small modules built here with torch::jit (the same contract a
// real exported model follows): loading, preprocessing sizes and mapping, every error path.
#include <fstream>

#include <catch2/catch.hpp>
#include <opencv2/imgcodecs.hpp>
#include <torch/script.h>

#include "g3ar/torch/torchscript_backbone.h"
#include "test_utils.h"

using namespace g3ar;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

namespace {

// depth = 1 + R channel and confidence = 1 + exp(G channel) of the model input, cameras from
// the view index: what comes back shows what went in.
const char* kForward = R"(
def forward(self, images):
    S = images.size(0)
    H = images.size(2)
    W = images.size(3)
    eye = torch.eye(3).unsqueeze(0).repeat(S, 1, 1)
    t = torch.zeros(S, 3, 1)
    t[:, 0, 0] = torch.arange(S).float()
    cam = torch.cat([eye, t], 2)
    K = torch.zeros(S, 3, 3)
    K[:, 0, 0] = float(W)
    K[:, 1, 1] = float(W)
    K[:, 0, 2] = W / 2.0
    K[:, 1, 2] = H / 2.0
    K[:, 2, 2] = 1.0
    depth = 1.0 + images[:, 0]
    conf = 1.0 + torch.exp(images[:, 1])
    return {"cam_from_world": cam, "intrinsics": K, "depth": DEPTH, "confidence": conf}
)";

struct StubOptions {
  std::string depth = "depth";
  std::string resize = "vggt-crop";
  int64_t target = 56;
  int64_t contract = 1;
  bool with_name = true;
  std::string extra;  // replaces the return statement when set
};

fs::path SaveStub(const fs::path& path, const StubOptions& options = {}) {
  torch::jit::Module module("stub");
  module.register_attribute("g3ar_contract", c10::IntType::get(), options.contract);
  if (options.with_name) module.register_attribute("g3ar_name", c10::StringType::get(), std::string("stub"));
  module.register_attribute("g3ar_resize", c10::StringType::get(), options.resize);
  module.register_attribute("g3ar_target_size", c10::IntType::get(), options.target);
  module.register_attribute("g3ar_patch_size", c10::IntType::get(), int64_t{14});
  module.register_attribute("g3ar_confidence", c10::StringType::get(), std::string("exp-plus-one"));
  module.register_attribute("g3ar_pixel_convention", c10::StringType::get(), std::string("half_centers"));
  std::string source = kForward;
  source.replace(source.find("DEPTH"), 5, options.depth);
  if (!options.extra.empty()) source.replace(source.find("    return"), std::string::npos, options.extra);
  module.define(source);
  module.save(path.string());
  return path;
}

// A folder of flat-colour images: image k has R = 40 k, G = 100, B = 200.
ImageCollection MakeImages(const fs::path& dir, const std::vector<std::pair<int, int>>& sizes) {
  fs::create_directories(dir / "images" / "f");
  for (size_t k = 0; k < sizes.size(); ++k) {
    const cv::Mat image(sizes[k].second, sizes[k].first, CV_8UC3, cv::Scalar(200, 100, 40.0 * k));  // BGR
    REQUIRE(cv::imwrite((dir / "images" / "f" / (std::to_string(k) + ".png")).string(), image));
  }
  return ImageCollection::FromFolders(dir / "images");
}

Chunk AllImages(const ImageCollection& images) {
  Chunk chunk;
  chunk.chunk_id = 3;
  for (image_t i = 0; i < images.NumImages(); ++i) chunk.members.push_back(i);
  chunk.core_images = chunk.members;
  return chunk;
}

}  // namespace

TEST_CASE("a contract module loads, runs on the chunk and fills every field of the prediction") {
  const fs::path dir = testing::FreshTempDir("torch_ok");
  const ImageCollection images = MakeImages(dir, {{112, 84}, {112, 84}, {112, 84}});
  TorchScriptBackboneOptions options;
  options.model_path = SaveStub(dir / "stub.pt");
  TorchScriptBackbone backbone(options);
  REQUIRE(backbone.Name() == "stub");
  REQUIRE(backbone.info().input.rule == ResizeRule::kVggtCrop);
  REQUIRE(backbone.info().input.target_size == 56);
  REQUIRE(backbone.info().confidence_kind == ConfidenceKind::kExpPlusOne);
  const ChunkPrediction prediction = backbone.Predict(images, AllImages(images));
  // vggt-crop at 56: width 56, height round(84 * 56 / 112 / 14) * 14 = 42.
  REQUIRE(prediction.width == 56);
  REQUIRE(prediction.height == 42);
  REQUIRE(prediction.chunk_id == 3);
  REQUIRE(prediction.backbone == "stub");
  REQUIRE(prediction.pixel_convention == PixelConvention::kHalfCenters);
  REQUIRE(prediction.images.size() == 3);
  for (int k = 0; k < 3; ++k) {
    const ImagePrediction& image = prediction.images[k];
    CAPTURE(k);
    REQUIRE(image.image_id == static_cast<image_t>(k));
    REQUIRE(image.cam_from_chunk.translation.isApprox(Eigen::Vector3d(k, 0, 0)));
    REQUIRE(image.K(0, 0) == 56.0);
    REQUIRE(image.K(1, 2) == 21.0);
    // The model saw the image's colours: depth = 1 + R, confidence = 1 + exp(G).
    REQUIRE((image.depth.array() - (1.0f + 40.0f * k / 255.0f)).abs().maxCoeff() < 1e-5f);
    REQUIRE((image.confidence.array() - (1.0f + std::exp(100.0f / 255.0f))).abs().maxCoeff() < 1e-5f);
    REQUIRE(image.confidence_normalized(0, 0) == Approx(1.0f - 1.0f / image.confidence(0, 0)));
    REQUIRE(image.valid.minCoeff() == 1);
    // Half-pixel centres: model pixel x maps to 2 x in the original (112 / 56); y to 2 y.
    REQUIRE(image.to_original.Apply({10.0, 7.0}).isApprox(Eigen::Vector2d(20.0, 14.0)));
    REQUIRE(image.to_original.original_width == 112);
  }
}

TEST_CASE("the model runs in the dtype asked for (bfloat16 on the CPU here)") {
  const fs::path dir = testing::FreshTempDir("torch_dtype");
  const ImageCollection images = MakeImages(dir, {{112, 84}, {112, 84}});
  TorchScriptBackboneOptions options;
  options.model_path = SaveStub(dir / "stub.pt");
  options.dtype = "bfloat16";
  const ChunkPrediction prediction = TorchScriptBackbone(options).Predict(images, AllImages(images));
  // The input went in as bfloat16 (8 bits of mantissa): 1 + 40 / 255 comes back rounded.
  const float expected = 1.0f + 40.0f / 255.0f;
  const float got = prediction.images[1].depth(5, 5);
  REQUIRE(got == Approx(expected).margin(1e-2));
  REQUIRE(got != expected);
}

TEST_CASE("images of several sizes are padded to one model size and their mappings say so") {
  const fs::path dir = testing::FreshTempDir("torch_mixed");
  const ImageCollection images = MakeImages(dir, {{112, 84}, {84, 112}});
  TorchScriptBackboneOptions options;
  StubOptions stub;
  stub.resize = "vggt-pad";
  options.model_path = SaveStub(dir / "stub.pt", stub);
  const ChunkPrediction prediction = TorchScriptBackbone(options).Predict(images, AllImages(images));
  REQUIRE(prediction.width == 56);
  REQUIRE(prediction.height == 56);
  // The portrait image is 42 x 56 after resizing, centred with 7 columns of padding each side.
  const ModelToOriginal& portrait = prediction.images[1].to_original;
  REQUIRE(portrait.Apply({7.0, 0.0}).isApprox(Eigen::Vector2d(0.0, 0.0)));
  REQUIRE(portrait.Apply({49.0, 56.0}).isApprox(Eigen::Vector2d(84.0, 112.0)));
  // Padding is white (1.0) in the model input, so depth there is 2.
  REQUIRE(prediction.images[1].depth(20, 2) == Approx(2.0f));
  REQUIRE(prediction.images[1].depth(20, 28) == Approx(1.0f + 40.0f / 255.0f));
}

TEST_CASE("modules that break the contract give errors naming the key or attribute") {
  const fs::path dir = testing::FreshTempDir("torch_bad");
  const ImageCollection images = MakeImages(dir, {{112, 84}, {112, 84}});
  const Chunk chunk = AllImages(images);
  const auto run = [&](const StubOptions& stub) {
    TorchScriptBackboneOptions options;
    options.model_path = SaveStub(dir / "bad.pt", stub);
    TorchScriptBackbone backbone(options);
    return backbone.Predict(images, chunk);
  };
  StubOptions wrong_shape;
  wrong_shape.depth = "depth.unsqueeze(-1).repeat(1, 1, 1, 2)";
  REQUIRE_THROWS_WITH(run(wrong_shape), Contains("output 'depth' has shape [2, 42, 56, 2]"));
  StubOptions nan;
  nan.depth = "depth * float('nan')";
  REQUIRE_THROWS_WITH(run(nan), Contains("output 'depth' holds NaN"));
  StubOptions integer;
  integer.depth = "depth.long()";
  REQUIRE_THROWS_WITH(run(integer), Contains("output 'depth' has dtype Long"));
  StubOptions missing;
  missing.extra = "    return {\"cam_from_world\": cam, \"intrinsics\": K, \"confidence\": conf}\n";
  REQUIRE_THROWS_WITH(run(missing), Contains("output has no 'depth'"));
  StubOptions not_rotation;
  not_rotation.extra = "    return {\"cam_from_world\": cam * 2.0, \"intrinsics\": K, \"depth\": depth, \"confidence\": conf}\n";
  REQUIRE_THROWS_WITH(run(not_rotation), Contains("'cam_from_world' of image 0 is not a rotation"));
  StubOptions not_dict;
  not_dict.extra = "    return depth\n";
  REQUIRE_THROWS_WITH(run(not_dict), Contains("forward must return Dict[str, Tensor]"));
  StubOptions unnamed;
  unnamed.with_name = false;
  REQUIRE_THROWS_WITH(run(unnamed), Contains("lacks the g3ar contract attribute 'g3ar_name'"));
  StubOptions future;
  future.contract = 2;
  REQUIRE_THROWS_WITH(run(future), Contains("declares g3ar_contract 2"));
  StubOptions rule;
  rule.resize = "stretch";
  REQUIRE_THROWS_WITH(run(rule), Contains("unknown resize rule 'stretch'"));
  // Files that are not modules, and bad options.
  TorchScriptBackboneOptions options;
  options.model_path = dir / "absent.pt";
  REQUIRE_THROWS_WITH(TorchScriptBackbone(options), Contains("no such file"));
  std::ofstream(dir / "junk.pt") << "not a zip archive";
  options.model_path = dir / "junk.pt";
  REQUIRE_THROWS_WITH(TorchScriptBackbone(options), Contains("cannot load TorchScript model"));
  options.model_path = SaveStub(dir / "ok.pt");
  options.dtype = "float64";
  REQUIRE_THROWS_WITH(TorchScriptBackbone(options), Contains("unknown dtype 'float64'"));
  options.dtype = "float32";
  options.device = "tpu";
  REQUIRE_THROWS_WITH(TorchScriptBackbone(options), Contains("unknown device 'tpu'"));
  // A missing image is named.
  fs::remove(dir / "images" / "f" / "1.png");
  options.device = "cpu";
  REQUIRE_THROWS_WITH(TorchScriptBackbone(options).Predict(images, chunk), Contains("1.png"));
}

// Run by tests/python/test_backbone_conversions.py after it exports a VGGT stand-in with
// g3ar.export: $G3AR_EXPORTED_MODEL is the file, $G3AR_EXPORTED_TRUTH holds, per view, the
// expected cam_from_world (12 numbers, row-major 3 x 4), fx, fy and depth. Hidden from ctest.
TEST_CASE("a file exported by g3ar.export runs here and gives back its cameras", "[.exported]") {
  const char* model = std::getenv("G3AR_EXPORTED_MODEL");
  const char* truth_path = std::getenv("G3AR_EXPORTED_TRUTH");
  REQUIRE(model != nullptr);
  REQUIRE(truth_path != nullptr);
  std::ifstream truth(truth_path);
  int views = 0, width = 0, height = 0;
  truth >> views >> width >> height;
  REQUIRE(views > 0);
  const fs::path dir = testing::FreshTempDir("torch_exported");
  std::vector<std::pair<int, int>> sizes(views, {width, height});
  const ImageCollection images = MakeImages(dir, sizes);
  TorchScriptBackboneOptions options;
  options.model_path = model;
  TorchScriptBackbone backbone(options);
  REQUIRE(backbone.Name() == "vggt");
  REQUIRE(backbone.info().input.convention == PixelConvention::kHalfCenters);
  const ChunkPrediction prediction = backbone.Predict(images, AllImages(images));
  REQUIRE(static_cast<int>(prediction.images.size()) == views);
  for (int k = 0; k < views; ++k) {
    Eigen::Matrix<double, 3, 4> expected;
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 4; ++c) truth >> expected(r, c);
    }
    double fx = 0, fy = 0, depth = 0;
    truth >> fx >> fy >> depth;
    const ImagePrediction& image = prediction.images[k];
    CAPTURE(k);
    REQUIRE((image.cam_from_chunk.ToMatrix3x4() - expected).cwiseAbs().maxCoeff() < 1e-5);
    REQUIRE(image.K(0, 0) == Approx(fx).epsilon(1e-5));
    REQUIRE(image.K(1, 1) == Approx(fy).epsilon(1e-5));
    REQUIRE(image.depth(3, 4) == Approx(depth).epsilon(1e-5));
  }
}
