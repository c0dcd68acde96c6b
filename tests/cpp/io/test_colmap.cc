// COLMAP binary model: written, read back, every field compared; damaged files rejected.
#include <fstream>
#include <random>

#include <catch2/catch.hpp>

#include "g3ar/io/colmap_binary.h"
#include "test_utils.h"

using namespace g3ar;
namespace fs = std::filesystem;

TEST_CASE("a COLMAP binary model round-trips every camera and pose") {
  std::mt19937_64 rng(3);
  std::vector<Camera> cameras = {Camera::FromFieldOfView(1800, 1350, 70.0), Camera::FromFieldOfView(1620, 1215, 66.0)};
  cameras[0].camera_id = 0;
  cameras[1].camera_id = 1;
  cameras[1].k1 = -0.025;
  cameras[1].k2 = 0.003;
  cameras[1].fy = cameras[1].fx * 1.001;
  std::vector<ColmapImage> images;
  for (image_t i = 0; i < 5; ++i) {
    ColmapImage image;
    image.image_id = 10 + i;
    image.camera_id = i == 4 ? 1 : 0;
    image.name = "flight/IMG_" + std::to_string(i) + ".jpg";
    image.cam_from_world = Rigid3d(testing::RandomRotation(rng), Eigen::Vector3d::Random() * 50.0);
    images.push_back(image);
  }
  const fs::path folder = testing::FreshTempDir("colmap_binary");
  WriteColmapBinaryModel(folder, cameras, images);
  const ColmapModel model = ReadColmapBinaryModel(folder);
  REQUIRE(model.cameras.size() == 2);
  REQUIRE(model.num_points == 0);
  for (size_t c = 0; c < 2; ++c) {
    const Camera &a = cameras[c], &b = model.cameras[c];
    REQUIRE(b.camera_id == a.camera_id);
    REQUIRE(b.width == a.width);
    REQUIRE(b.height == a.height);
    REQUIRE(b.convention == PixelConvention::kIntegerCenters);
    REQUIRE(b.fx == Approx(a.fx).epsilon(1e-15));
    REQUIRE(b.fy == Approx(a.fy).epsilon(1e-15));
    REQUIRE(b.cx == Approx(a.cx).epsilon(1e-15));
    REQUIRE(b.cy == Approx(a.cy).epsilon(1e-15));
    REQUIRE(b.k1 == a.k1);
    REQUIRE(b.k2 == a.k2);
  }
  REQUIRE(model.images.size() == images.size());
  for (size_t k = 0; k < images.size(); ++k) {
    const ColmapImage &a = images[k], &b = model.images[k];
    REQUIRE(b.image_id == a.image_id);
    REQUIRE(b.camera_id == a.camera_id);
    REQUIRE(b.name == a.name);
    REQUIRE(testing::RotationErrorDeg(b.cam_from_world.rotation, a.cam_from_world.rotation) < 1e-9);
    REQUIRE((b.cam_from_world.translation - a.cam_from_world.translation).norm() < 1e-12);
  }
  // Truncated images.bin: an error naming the file.
  fs::resize_file(folder / "images.bin", fs::file_size(folder / "images.bin") - 9);
  REQUIRE_THROWS_WITH(ReadColmapBinaryModel(folder), Catch::Contains("images.bin"));
  // An unknown camera model.
  {
    std::fstream file(folder / "cameras.bin", std::ios::in | std::ios::out | std::ios::binary);
    file.seekp(8 + 4);
    const int32_t model_id = 11;
    file.write(reinterpret_cast<const char*>(&model_id), 4);
  }
  REQUIRE_THROWS_WITH(ReadColmapBinaryModel(folder), Catch::Contains("model 11"));
}
