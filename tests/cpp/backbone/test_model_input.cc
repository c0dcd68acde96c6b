// The resize rules of the published models and the model-to-original mapping they record.
#include <catch2/catch.hpp>

#include "g3ar/backbone/model_input.h"

using namespace g3ar;
using Catch::Matchers::Contains;

TEST_CASE("resize rules give the published models' input sizes") {
  ModelInputOptions vggt;  // crop, 518, 14
  ModelInputLayout l = PlanModelInput(1800, 1350, vggt);
  // H = round(1350 * 518 / 1800 / 14) * 14 = round(27.75) * 14 = 392.
  REQUIRE(l.model_width == 518);
  REQUIRE(l.model_height == 392);
  REQUIRE(l.left == 0);
  REQUIRE(l.top == 0);
  l = PlanModelInput(1000, 2000, vggt);  // portrait: 1036 tall, centre-cropped to 518
  REQUIRE(l.resized_height == 1036);
  REQUIRE(l.model_height == 518);
  REQUIRE(l.top == 259);
  ModelInputOptions pad = vggt;
  pad.rule = ResizeRule::kVggtPad;
  l = PlanModelInput(1000, 2000, pad);
  REQUIRE(l.resized_width == 266);  // round(1000 * 518 / 2000 / 14) * 14 = 19 * 14
  REQUIRE(l.model_width == 518);
  REQUIRE(l.left == -126);
  ModelInputOptions pi3;
  pi3.rule = ResizeRule::kPixelLimit;
  l = PlanModelInput(1800, 1350, pi3);
  REQUIRE(l.model_width % 14 == 0);
  REQUIRE(l.model_height % 14 == 0);
  REQUIRE(l.model_width * l.model_height <= 255000);
  REQUIRE(l.model_width == 574);  // sqrt(255000 / 2430000) * 1800 = 583.1 -> 42 * 14 = 588 too large
  REQUIRE(l.model_height == 434);
  ModelInputOptions da3;
  da3.rule = ResizeRule::kUpperBoundResize;
  da3.target_size = 504;
  l = PlanModelInput(1800, 1350, da3);
  REQUIRE(l.model_width == 504);
  REQUIRE(l.model_height == 378);  // 1350 * 504 / 1800 = 378 = 27 * 14
  REQUIRE(ResizeRuleFromName("upper-bound-resize") == ResizeRule::kUpperBoundResize);
  REQUIRE_THROWS_WITH(ResizeRuleFromName("stretch"), Contains("unknown resize rule 'stretch'"));
  ModelInputOptions bad = vggt;
  bad.target_size = 500;
  REQUIRE_THROWS_WITH(PlanModelInput(100, 100, bad), Contains("multiple of patch_size"));
  REQUIRE_THROWS_WITH(PlanModelInput(0, 100, vggt), Contains("not positive"));
}

TEST_CASE("model-to-original mappings invert the resize and the crop exactly, in both conventions") {
  ModelInputLayout l;
  l.original_width = 1000;
  l.original_height = 2000;
  l.resized_width = 518;
  l.resized_height = 1036;
  l.left = 0;
  l.top = 259;
  l.model_width = l.model_height = 518;
  for (PixelConvention convention : {PixelConvention::kIntegerCenters, PixelConvention::kHalfCenters}) {
    const double c = convention == PixelConvention::kIntegerCenters ? 0.5 : 0.0;
    const ModelToOriginal m = l.ToOriginal(convention);
    // Forward map of an original pixel: resize (x + c) s - c, then the window.
    const Eigen::Vector2d original(123.25, 1500.5);
    const double s = 0.518;
    const Eigen::Vector2d model((original.x() + c) * s - c, (original.y() + c) * s - c - 259);
    REQUIRE(m.Apply(model).isApprox(original, 1e-12));
    REQUIRE(m.Invert(original).isApprox(model, 1e-12));
  }
  // Integer centres: the first model pixel's centre is where the first resized pixel's centre is.
  const ModelToOriginal m = l.ToOriginal(PixelConvention::kIntegerCenters);
  REQUIRE(m.Apply({0, 0}).x() == Approx(0.5 / 0.518 - 0.5));
}

TEST_CASE("chunks of mixed sizes are padded to the largest model size, centred") {
  ModelInputOptions pad;
  pad.rule = ResizeRule::kUpperBoundResize;
  pad.target_size = 504;
  const std::vector<ModelInputLayout> layouts = PlanChunkInput({{1800, 1350}, {1620, 1215}, {1350, 1800}}, pad);
  for (const ModelInputLayout& l : layouts) {
    REQUIRE(l.model_width == 504);
    REQUIRE(l.model_height == 504);
  }
  REQUIRE(layouts[0].top == -63);   // 378 tall in 504
  REQUIRE(layouts[2].left == -63);  // 378 wide in 504
  REQUIRE(layouts[1].resized_width == 504);
}
