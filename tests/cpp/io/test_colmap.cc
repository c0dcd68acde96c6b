// COLMAP binary model: written, read back, every field compared; damaged files rejected.
#include <fstream>
#include <random>

#include <catch2/catch.hpp>

#include "g3ar/core/binary_io.h"
#include "g3ar/io/colmap_binary.h"
#include "g3ar/io/ply.h"
#include "test_utils.h"

using namespace g3ar;
namespace fs = std::filesystem;

namespace {

struct TestModel {
  std::vector<Camera> cameras;
  std::vector<ColmapImage> images;
  std::vector<ColmapPoint3D> points;
};

TestModel MakeTestModel() {
  std::mt19937_64 rng(3);
  TestModel model;
  model.cameras = {Camera::FromFieldOfView(1800, 1350, 70.0), Camera::FromFieldOfView(1620, 1215, 66.0)};
  model.cameras[0].camera_id = 0;
  model.cameras[1].camera_id = 1;
  model.cameras[1].k1 = -0.025;
  model.cameras[1].k2 = 0.003;
  model.cameras[1].fy = model.cameras[1].fx * 1.001;
  model.cameras.push_back(Camera::FromFieldOfView(4000, 3000, 73.0));  // SIMPLE_RADIAL: one f, k1
  model.cameras[2].camera_id = 2;
  model.cameras[2].k1 = -0.0123;
  for (image_t i = 0; i < 5; ++i) {
    ColmapImage image;
    image.image_id = 10 + i;
    image.camera_id = i == 4 ? 1 : (i == 3 ? 2 : 0);
    image.name = "flight/IMG_" + std::to_string(i) + ".jpg";
    image.cam_from_world = Rigid3d(testing::RandomRotation(rng), Eigen::Vector3d::Random() * 50.0);
    model.images.push_back(image);
  }
  // Three points; images 10 .. 13 see some of them, 14 none; one 2-D point of image 10 observes
  // nothing.
  std::uniform_real_distribution<double> pixel(0, 1000);
  const std::vector<std::vector<image_t>> tracks = {{10, 11, 12}, {11, 13}, {10, 12, 13}};
  model.images[0].points2D.push_back(testing::Draw2(pixel, rng));
  model.images[0].point3D_ids.push_back(-1);
  for (size_t p = 0; p < tracks.size(); ++p) {
    ColmapPoint3D point;
    point.point3D_id = p;
    point.xyz = Eigen::Vector3d::Random() * 30.0;
    point.color = {static_cast<uint8_t>(40 * p), 200, static_cast<uint8_t>(7 + p)};
    point.error = 0.25 + 0.5 * static_cast<double>(p);
    for (image_t id : tracks[p]) {
      ColmapImage& image = model.images[id - 10];
      point.track.emplace_back(id, static_cast<uint32_t>(image.points2D.size()));
      image.points2D.push_back(testing::Draw2(pixel, rng));
      image.point3D_ids.push_back(static_cast<int64_t>(p));
    }
    model.points.push_back(point);
  }
  return model;
}

void RequireSameModel(const TestModel& written, const ColmapModel& model) {
  REQUIRE(model.cameras.size() == written.cameras.size());
  REQUIRE(model.num_points == written.points.size());
  for (size_t c = 0; c < written.cameras.size(); ++c) {
    const Camera &a = written.cameras[c], &b = model.cameras[c];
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
  REQUIRE(model.images.size() == written.images.size());
  for (size_t k = 0; k < written.images.size(); ++k) {
    const ColmapImage &a = written.images[k], &b = model.images[k];
    REQUIRE(b.image_id == a.image_id);
    REQUIRE(b.camera_id == a.camera_id);
    REQUIRE(b.name == a.name);
    REQUIRE(testing::RotationErrorDeg(b.cam_from_world.rotation, a.cam_from_world.rotation) < 1e-9);
    REQUIRE((b.cam_from_world.translation - a.cam_from_world.translation).norm() < 1e-12);
    REQUIRE(b.point3D_ids == a.point3D_ids);
    REQUIRE(b.points2D.size() == a.points2D.size());
    for (size_t p = 0; p < a.points2D.size(); ++p) REQUIRE((b.points2D[p] - a.points2D[p]).norm() < 1e-4);
  }
  REQUIRE(model.points.size() == written.points.size());
  for (size_t p = 0; p < written.points.size(); ++p) {
    const ColmapPoint3D &a = written.points[p], &b = model.points[p];
    REQUIRE(b.point3D_id == a.point3D_id);
    REQUIRE((b.xyz - a.xyz).norm() < 1e-12);
    REQUIRE(b.color == a.color);
    REQUIRE(b.error == Approx(a.error).epsilon(1e-8));
    REQUIRE(b.track == a.track);
  }
}

}  // namespace

TEST_CASE("a COLMAP text model round-trips every camera and pose, bad lines are named") {
  const TestModel written = MakeTestModel();
  const fs::path folder = testing::FreshTempDir("colmap_text");
  WriteColmapTextModel(folder, written.cameras, written.images, written.points);
  RequireSameModel(written, ReadColmapTextModel(folder));
  // The camera models: PINHOLE without distortion, OPENCV for fx != fy, SIMPLE_RADIAL for one f
  // and k1.
  {
    std::ifstream in(folder / "cameras.txt");
    const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    CHECK_THAT(text, Catch::Contains("1 PINHOLE 1800 1350") && Catch::Contains("2 OPENCV 1620 1215") &&
                         Catch::Contains("3 SIMPLE_RADIAL 4000 3000"));
  }
  // A track whose 2-D point does not name its point back is refused.
  {
    TestModel broken = written;
    broken.images[1].point3D_ids[0] = 2;
    CHECK_THROWS_WITH(WriteColmapTextModel(testing::FreshTempDir("colmap_broken"), broken.cameras, broken.images,
                                           broken.points),
                      Catch::Contains("does not name it back"));
  }
  // Images listed without their empty POINTS2D lines (as some tools write them) read the same;
  // without points3D.txt the model has no points.
  TestModel without_points = written;
  without_points.points.clear();
  fs::remove(folder / "points3D.txt");
  {
    std::ifstream in(folder / "images.txt");
    std::string line, compact;
    while (std::getline(in, line)) {
      if (!line.empty()) compact += line + "\n";
    }
    in.close();
    std::ofstream(folder / "images.txt") << compact;
  }
  RequireSameModel(without_points, ReadColmapTextModel(folder));
  std::ofstream(folder / "cameras.txt") << "# header\n1 PINHOLE 640 480 500 500 320\n";
  REQUIRE_THROWS_WITH(ReadColmapTextModel(folder), Catch::Contains("cameras.txt:2"));
  std::ofstream(folder / "cameras.txt") << "1 FISHEYE 640 480 500 320 240 0.1\n";
  REQUIRE_THROWS_WITH(ReadColmapTextModel(folder), Catch::Contains("FISHEYE"));
  std::ofstream(folder / "cameras.txt") << "1 SIMPLE_RADIAL 640 480 500 320 240 0.1\n";
  std::ofstream(folder / "images.txt") << "1 1 0 0 0 0 0 0\n";
  REQUIRE_THROWS_WITH(ReadColmapTextModel(folder), Catch::Contains("images.txt:1"));
}

TEST_CASE("a COLMAP binary model round-trips every camera and pose") {
  const TestModel written = MakeTestModel();
  const fs::path folder = testing::FreshTempDir("colmap_binary");
  WriteColmapBinaryModel(folder, written.cameras, written.images, written.points);
  RequireSameModel(written, ReadColmapBinaryModel(folder));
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

// Found by tests/fuzz (fuzz_colmap_binary): an id past 2^63 - 1 overflowed the conversion to a
// signed id (undefined behaviour), and 0 became "observes nothing" without a word.
TEST_CASE("a COLMAP binary point3D id that is no COLMAP id is refused, naming the image") {
  TestModel model = MakeTestModel();
  model.images[4].points2D.emplace_back(5.0, 6.0);  // the last bytes of images.bin: its point3D id
  model.images[4].point3D_ids.push_back(-1);
  const fs::path folder = testing::FreshTempDir("colmap_binary_ids");
  WriteColmapBinaryModel(folder, model.cameras, model.images, model.points);
  REQUIRE(ReadColmapBinaryModel(folder).images[4].point3D_ids.back() == -1);
  for (const uint64_t id : {uint64_t{1} << 63, uint64_t{0}}) {
    std::fstream file(folder / "images.bin", std::ios::in | std::ios::out | std::ios::binary);
    file.seekp(-8, std::ios::end);
    file.write(reinterpret_cast<const char*>(&id), 8);
    file.close();
    REQUIRE_THROWS_AS(ReadColmapBinaryModel(folder), std::invalid_argument);
    REQUIRE_THROWS_WITH(ReadColmapBinaryModel(folder), Catch::Contains("flight/IMG_4.jpg") &&
                                                           Catch::Contains("which is no COLMAP id"));
  }
}

// Found by tests/fuzz (fuzz_ply): a header with fewer properties was read past its end, and a
// vertex count the file cannot hold sized the cloud before a byte of it was read.
TEST_CASE("a PLY whose header lacks properties or announces more vertices than it holds is refused") {
  const fs::path folder = testing::FreshTempDir("ply_damaged");
  PointCloud cloud;
  cloud.points = {Eigen::Vector3f(1, 2, 3), Eigen::Vector3f(4, 5, 6)};
  cloud.colors = {{10, 20, 30}, {40, 50, 60}};
  WritePly(folder / "points.ply", cloud);
  const PointCloud read = ReadPly(folder / "points.ply");
  REQUIRE(read.points == cloud.points);
  REQUIRE(read.colors == cloud.colors);
  const std::string properties =
      "property float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\n"
      "property uchar blue\n";
  const std::string body(30, '\0');  // two vertices
  WriteTextFile(folder / "few.ply", "ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\n"
                                    "end_header\n" + body);
  REQUIRE_THROWS_WITH(ReadPly(folder / "few.ply"), Catch::Contains("unsupported vertex properties"));
  for (const char* count : {"3", "1000000000000", "-1"}) {
    WriteTextFile(folder / "many.ply", "ply\nformat binary_little_endian 1.0\nelement vertex " + std::string(count) +
                                           "\n" + properties + "end_header\n" + body);
    REQUIRE_THROWS_AS(ReadPly(folder / "many.ply"), std::invalid_argument);
    REQUIRE_THROWS_WITH(ReadPly(folder / "many.ply"), Catch::Contains("the file holds 30 bytes of them"));
  }
}
