// Point cloud export (confidence filter, voxels) and nerfstudio transforms.json on constructed
// reconstructions, every written value checked.
#include <fstream>
#include <random>

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include "g3ar/io/exports.h"
#include "test_utils.h"

using namespace g3ar;
namespace fs = std::filesystem;

TEST_CASE("point cloud export filters by confidence and component, and averages voxels") {
  Reconstruction r;
  r.points.resize(5, 3);
  r.points << 0.1f, 0.1f, 0.1f,  //
      0.3f, 0.3f, 0.3f,          // same unit voxel as the first
      2.5f, 0.5f, 0.5f,          // another voxel
      0.2f, 0.2f, 0.2f,          // low confidence
      0.1f, 0.1f, 0.1f;          // other component
  r.colors.resize(5, 3);
  r.colors << 10, 20, 30, 20, 40, 60, 1, 2, 3, 0, 0, 0, 9, 9, 9;
  r.point_confidence.resize(5);
  r.point_confidence << 0.9f, 0.5f, 0.7f, 0.05f, 1.0f;
  r.point_component = {0, 0, 0, 0, 1};
  PointCloudExportOptions options;
  options.min_confidence = 0.1f;
  const PointCloud all = ExportPointCloud(r, options);
  REQUIRE(all.points.size() == 3);
  REQUIRE(all.confidence == std::vector<float>{0.9f, 0.5f, 0.7f});
  options.voxel_size = 1.0;
  const PointCloud voxels = ExportPointCloud(r, options);
  REQUIRE(voxels.points.size() == 2);
  REQUIRE((voxels.points[0] - Eigen::Vector3f(0.2f, 0.2f, 0.2f)).norm() < 1e-6);
  REQUIRE(voxels.colors[0] == Eigen::Matrix<uint8_t, 3, 1>(15, 30, 45));
  REQUIRE(voxels.confidence[0] == 0.9f);  // the highest of the voxel
  REQUIRE((voxels.points[1] - Eigen::Vector3f(2.5f, 0.5f, 0.5f)).norm() < 1e-6);
  options.component = 1;
  options.voxel_size = 0;
  REQUIRE(ExportPointCloud(r, options).points.size() == 1);
  options.min_confidence = 2.0f;
  REQUIRE_THROWS_AS(ExportPointCloud(r, options), std::invalid_argument);
}

TEST_CASE("nerfstudio transforms.json: camera-to-world in OpenGL axes, intrinsics, relative paths") {
  const fs::path root = testing::FreshTempDir("nerfstudio");
  std::vector<ImageInfo> infos(3);
  for (int k = 0; k < 3; ++k) {
    infos[k].name = "f/" + std::to_string(k) + ".jpg";
    infos[k].sequence_id = 0;
    infos[k].frame = k;
  }
  const ImageCollection images = ImageCollection::FromImages(infos, {"f"}, root / "images");
  std::mt19937_64 rng(2);
  Reconstruction r;
  for (image_t i = 0; i < 3; ++i) {
    RegisteredImage image;
    image.image_id = i;
    image.camera = Camera::FromFieldOfView(800, 600, 60.0);
    image.camera.k1 = 0.01 * i;
    image.cam_from_world = Rigid3d(testing::RandomRotation(rng), Eigen::Vector3d::Random() * 5.0);
    image.component = i == 2 ? 1 : 0;
    r.images.push_back(image);
  }
  WriteNerfstudioTransforms(root / "transforms.json", r, images);
  std::ifstream in(root / "transforms.json");
  const nlohmann::json json = nlohmann::json::parse(in);
  REQUIRE(json["camera_model"] == "OPENCV");
  REQUIRE(json["frames"].size() == 2);  // component 0 only
  for (size_t k = 0; k < 2; ++k) {
    const nlohmann::json& frame = json["frames"][k];
    const RegisteredImage& image = r.images[k];
    REQUIRE(frame["file_path"] == "images/f/" + std::to_string(k) + ".jpg");
    Eigen::Matrix4d m;
    for (int row = 0; row < 4; ++row) {
      for (int col = 0; col < 4; ++col) m(row, col) = frame["transform_matrix"][row][col].get<double>();
    }
    // Undo the OpenGL flip: world_from_cam (OpenCV) = m * diag(1, -1, -1, 1).
    const Eigen::Matrix4d world_from_cam = m * Eigen::Vector4d(1, -1, -1, 1).asDiagonal();
    REQUIRE((world_from_cam.inverse() - image.cam_from_world.ToMatrix()).norm() < 1e-9);
    REQUIRE(frame["fl_x"].get<double>() == Approx(image.camera.fx));
    REQUIRE(frame["cx"].get<double>() == Approx(image.camera.cx + 0.5));  // COLMAP's pixel centres
    REQUIRE(frame["w"] == 800);
    REQUIRE(frame["h"] == 600);
    REQUIRE(frame["k1"].get<double>() == Approx(image.camera.k1));
  }
  REQUIRE_THROWS_AS(WriteNerfstudioTransforms(root / "none.json", r, images, 7), std::invalid_argument);
}
