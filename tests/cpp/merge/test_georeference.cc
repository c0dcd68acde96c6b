// Georeferencing: a reconstruction in an arbitrary similarity frame is moved into metres of a
// local ENU frame from noisy GPS with an outlier; a straight strip is left alone.
#include <random>

#include <catch2/catch.hpp>

#include "g3ar/core/geodesy.h"
#include "g3ar/core/logging.h"
#include "g3ar/merge/georeference.h"
#include "test_utils.h"

using namespace g3ar;

namespace {

struct GeoScene {
  ImageCollection images;
  Reconstruction reconstruction;
  std::vector<Eigen::Vector3d> true_enu;  // centres in the ENU frame of EnuOriginOf(images)
};

GeoScene MakeGeoScene(bool straight, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, 1.0);
  const EnuFrame site(Eigen::Vector3d(41.03, -83.30, 280.0));
  std::vector<Eigen::Vector3d> centres;
  std::vector<ImageInfo> infos;
  for (int k = 0; k < 20; ++k) {
    const Eigen::Vector3d c(20.0 * (k % 5), straight ? 0.0 : 25.0 * (k / 5), 70.0 + noise(rng));
    centres.push_back(c);
    Eigen::Vector3d gps_enu = c + testing::Draw3(noise, rng).cwiseProduct(Eigen::Vector3d(1, 1, 2));
    if (k == 7) gps_enu += Eigen::Vector3d(60, -40, 30);  // a GPS outlier
    const Eigen::Vector3d geo = site.GeodeticFromEnu(gps_enu);
    ImageInfo info;
    info.name = std::to_string(k) + ".jpg";
    info.sequence_id = 0;
    info.frame = k;
    info.gps = GpsPosition{geo[0], geo[1], geo[2]};
    infos.push_back(info);
  }
  GeoScene scene;
  scene.images = ImageCollection::FromImages(infos, {"f"});
  const EnuFrame enu(EnuOriginOf(scene.images));
  const Sim3d world_from_enu = testing::RandomSim3(rng, 1.0, 5.0);
  for (int k = 0; k < 20; ++k) {
    const Eigen::Vector3d c = enu.EnuFromGeodetic(site.GeodeticFromEnu(centres[k]));
    scene.true_enu.push_back(c);
    RegisteredImage image;
    image.image_id = static_cast<image_t>(k);
    image.camera = Camera::FromFieldOfView(800, 600, 60.0);
    const Eigen::Quaterniond cam_from_enu = testing::RandomRotation(rng);
    image.cam_from_world = world_from_enu.TransformCameraPose(Rigid3d(cam_from_enu, -(cam_from_enu * c)));
    scene.reconstruction.images.push_back(image);
  }
  scene.reconstruction.points.resize(1, 3);
  scene.reconstruction.points.row(0) = (world_from_enu * scene.true_enu[3]).cast<float>().transpose();
  scene.reconstruction.point_component = {0};
  return scene;
}

}  // namespace

TEST_CASE("georeferencing moves a component into metres of local ENU despite a GPS outlier") {
  GeoScene scene = MakeGeoScene(false, 5);
  const std::vector<GeoreferenceResult> results = Georeference(&scene.reconstruction, scene.images);
  REQUIRE(results.size() == 1);
  const GeoreferenceResult& result = results[0];
  CAPTURE(result.mean_error_m, result.median_error_m, result.max_error_m);
  REQUIRE(result.num_images == 20);
  REQUIRE(result.median_error_m < 3.0);   // GPS noise ~1 m horizontally, 2 m vertically
  REQUIRE(result.max_error_m > 50.0);     // the outlier stands out instead of pulling the fit
  for (size_t k = 0; k < 20; ++k) {
    CAPTURE(k);
    REQUIRE((scene.reconstruction.images[k].ProjectionCenter() - scene.true_enu[k]).norm() < 3.0);
  }
  REQUIRE((scene.reconstruction.points.row(0).transpose().cast<double>() - scene.true_enu[3]).norm() < 3.0);
}

TEST_CASE("a straight strip is not georeferenced (rotation about it is open), no GPS gives nothing") {
  GeoScene scene = MakeGeoScene(true, 6);
  const Rigid3d before = scene.reconstruction.images[0].cam_from_world;
  REQUIRE(Georeference(&scene.reconstruction, scene.images).empty());
  REQUIRE(scene.reconstruction.images[0].cam_from_world.translation == before.translation);
  std::vector<ImageInfo> infos(3);
  for (int k = 0; k < 3; ++k) {
    infos[k].name = std::to_string(k);
    infos[k].sequence_id = 0;
    infos[k].frame = k;
  }
  const ImageCollection no_gps = ImageCollection::FromImages(infos, {"f"});
  REQUIRE(Georeference(&scene.reconstruction, no_gps).empty());
  REQUIRE_THROWS_AS(EnuOriginOf(no_gps), std::invalid_argument);
}

TEST_CASE("a component whose reconstructed centres lie on a line is left as it is, not an error") {
  GeoScene scene = MakeGeoScene(false, 8);  // GPS spread in two directions
  for (size_t k = 0; k < scene.reconstruction.images.size(); ++k) {
    // A backbone that put every camera on one line.
    scene.reconstruction.images[k].cam_from_world = Rigid3d(Eigen::Quaterniond::Identity(),
                                                            Eigen::Vector3d(-static_cast<double>(k), 0, 0));
  }
  const Rigid3d before = scene.reconstruction.images[3].cam_from_world;
  REQUIRE(Georeference(&scene.reconstruction, scene.images).empty());
  REQUIRE(scene.reconstruction.images[3].cam_from_world.translation == before.translation);
}
