#include <fstream>
#include <numeric>

#include <catch2/catch.hpp>

#include "g3ar/core/geodesy.h"
#include "g3ar/io/ply.h"
#include "g3ar/synth/survey.h"
#include "test_utils.h"

using namespace g3ar;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

TEST_CASE("geodesy: ENU round trip and metric distances") {
  const EnuFrame enu(Eigen::Vector3d(47.3769, 8.5417, 408.0));
  const Eigen::Vector3d point(1234.5, -987.25, 55.0);
  REQUIRE((enu.EnuFromGeodetic(enu.GeodeticFromEnu(point)) - point).norm() < 1e-6);
  // 1 arc-second of latitude is about 30.9 m.
  const Eigen::Vector3d north = enu.EnuFromGeodetic(Eigen::Vector3d(47.3769 + 1.0 / 3600, 8.5417, 408.0));
  REQUIRE(north.y() == Approx(30.88).margin(0.05));
  REQUIRE(std::abs(north.x()) < 1e-6);
}

TEST_CASE("flight plans: nadir cameras look down, obliques are pitched, orbits look inwards") {
  const Camera camera = Camera::FromFieldOfView(640, 480, 70.0);
  FlightSpec nadir;
  nadir.half_extent = {60, 50};
  const auto views = PlanFlight(nadir, camera);
  REQUIRE(views.size() > 10);
  for (const PlannedView& view : views) {
    const Eigen::Vector3d optical_axis = view.cam_from_world.rotation.conjugate() * Eigen::Vector3d::UnitZ();
    REQUIRE((optical_axis - Eigen::Vector3d(0, 0, -1)).norm() < 1e-9);
    REQUIRE(view.cam_from_world.Inverse().translation.z() == Approx(nadir.altitude));
  }
  REQUIRE(views.back().timestamp > views.front().timestamp);
  FlightSpec oblique = nadir;
  oblique.pattern = FlightPattern::kOblique;
  oblique.pitch_deg = 40;
  for (const PlannedView& view : PlanFlight(oblique, camera)) {
    const Eigen::Vector3d axis = view.cam_from_world.rotation.conjugate() * Eigen::Vector3d::UnitZ();
    REQUIRE(std::acos(-axis.z()) * 180 / M_PI == Approx(40.0).margin(1e-6));
  }
  FlightSpec orbit = nadir;
  orbit.pattern = FlightPattern::kOrbit;
  orbit.pitch_deg = 45;
  for (const PlannedView& view : PlanFlight(orbit, camera)) {
    const Eigen::Vector3d center = view.cam_from_world.Inverse().translation;
    const Eigen::Vector3d axis = view.cam_from_world.rotation.conjugate() * Eigen::Vector3d::UnitZ();
    REQUIRE(axis.head<2>().dot(-center.head<2>()) > 0);  // towards the orbit centre
  }
  FlightSpec bad = nadir;
  bad.altitude = 1;
  REQUIRE_THROWS_WITH(PlanFlight(bad, camera), Contains("altitude must exceed 5 m"));
}

TEST_CASE("surveys are deterministic by seed, with GPS noise as configured") {
  const SyntheticSurvey a = SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 3));
  const SyntheticSurvey b = SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 3));
  const SyntheticSurvey c = SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 4));
  REQUIRE(a.images().size() == b.images().size());
  REQUIRE(a.images().size() >= 50);
  REQUIRE(a.images().size() <= 80);
  bool gps_differs = false;
  std::vector<double> errors;
  for (size_t k = 0; k < a.images().size(); ++k) {
    REQUIRE(a.images()[k].gps.latitude == b.images()[k].gps.latitude);
    REQUIRE(a.images()[k].name == b.images()[k].name);
    gps_differs |= a.images()[k].gps.latitude != c.images()[k].gps.latitude;
    const Eigen::Vector3d enu = a.enu().EnuFromGeodetic(
        Eigen::Vector3d(a.images()[k].gps.latitude, a.images()[k].gps.longitude, a.images()[k].gps.altitude));
    errors.push_back((enu - a.images()[k].cam_from_world.Inverse().translation).head<2>().squaredNorm());
  }
  REQUIRE(gps_differs);
  const double horizontal_rms = std::sqrt(std::accumulate(errors.begin(), errors.end(), 0.0) / errors.size());
  REQUIRE(horizontal_rms == Approx(1.5 * std::sqrt(2.0)).epsilon(0.35));  // sigma 1.5 m per axis
  REQUIRE(a.scene().triangles().size() == b.scene().triangles().size());
  REQUIRE(a.scene().vertices()[1234] == b.scene().vertices()[1234]);
}

TEST_CASE("shuffled and dropped frame orders reach the manifest") {
  SurveyOptions options = SurveyOptions::Preset("tiny", 5);
  options.flights[0].frame_order = FrameOrder::kShuffled;
  options.flights[1].frame_order = FrameOrder::kDropped;
  const SyntheticSurvey survey = SyntheticSurvey::Make(options);
  const ImageCollection collection = survey.Collection();
  size_t out_of_order = 0;
  for (const SurveyImage& image : survey.images()) {
    if (image.flight == 0) {
      REQUIRE(image.frame.has_value());
      REQUIRE_FALSE(image.timestamp.has_value());
      out_of_order += *image.frame != image.plan_index;
    } else {
      REQUIRE_FALSE(image.frame.has_value());
      REQUIRE(image.name.find("img_") != std::string::npos);
    }
  }
  REQUIRE(out_of_order > 10);
  for (const ImageInfo& info : collection.images()) {
    REQUIRE(info.has_frame == (info.sequence_id == 0));
  }
}

TEST_CASE("a written dataset reads back: manifest, COLMAP ground truth, points, depth") {
  const fs::path root = testing::FreshTempDir("dataset");
  SurveyOptions options = SurveyOptions::Preset("tiny", 6);
  options.flights.resize(1);
  options.flights[0].half_extent = {20, 20};  // a handful of images
  options.image_width = 160;
  options.image_height = 120;
  const SyntheticSurvey survey = SyntheticSurvey::Make(options);
  DatasetWriteOptions write;
  write.depth_maps = true;
  write.point_spacing = 4.0;
  const size_t written = survey.WriteDataset(root, write);
  REQUIRE(written == survey.images().size());
  const ImageCollection collection = ImageCollection::FromDataset(root);
  REQUIRE(collection.NumImages() == written);
  REQUIRE(collection.Image(0).gps.has_value());
  REQUIRE(collection.Image(0).intrinsics.fx.value() == Approx(survey.camera().fx));
  REQUIRE(collection.Image(1).timestamp.value() > collection.Image(0).timestamp.value());
  std::ifstream images_txt(root / "gt" / "images.txt");
  std::string line;
  size_t pose_lines = 0;
  while (std::getline(images_txt, line)) pose_lines += !line.empty() && line[0] != '#';
  REQUIRE(pose_lines == written);
  const PointCloud cloud = ReadPly(root / "gt" / "points.ply");
  REQUIRE(cloud.points.size() > 1000);
  fs::path depth = root / "gt" / "depth" / collection.Image(0).name;
  depth.replace_extension(".npy");
  REQUIRE(fs::file_size(depth) == 128 + 160 * 120 * 4);
  // Ground truth matched by name carries the true poses under the collection's ids.
  const auto truth = survey.GroundTruth(collection);
  REQUIRE(truth.size() == written);
  REQUIRE((truth[0].cam_from_world.translation -
           survey.images()[*survey.FindImage(collection.Image(0).name)].cam_from_world.translation)
              .norm() == 0.0);
}

TEST_CASE("the ground-truth points cover what the cameras see, beyond the surveyed area too") {
  const fs::path root = testing::FreshTempDir("coverage");
  SurveyOptions options = SurveyOptions::Preset("tiny", 4);
  options.flights = {options.flights[1]};  // the oblique lines, which look past the area's edges
  options.image_width = 160;
  options.image_height = 120;
  const SyntheticSurvey survey = SyntheticSurvey::Make(options);
  DatasetWriteOptions write;
  write.point_spacing = 3.0;
  survey.WriteDataset(root, write);
  const PointCloud cloud = ReadPly(root / "gt" / "points.ply");
  REQUIRE(cloud.points.size() > 1000);
  // Rays through a grid of pixels of every third view: each surface they hit has ground-truth
  // points near it (random samples 3 m apart: the nearest is within 6 m but for one in ~10^5).
  const Camera& camera = survey.camera();
  const double half_x = 0.5 * options.scene.size_x, half_y = 0.5 * options.scene.size_y;
  size_t hits = 0, beyond = 0;
  double worst = 0;
  for (size_t i = 0; i < survey.images().size(); i += 3) {
    const Rigid3d world_from_cam = survey.images()[i].cam_from_world.Inverse();
    for (double u = 8; u < camera.width; u += 24) {
      for (double v = 8; v < camera.height; v += 24) {
        const Eigen::Vector3d ray = world_from_cam.rotation * camera.CamFromImg({u, v}).homogeneous().normalized();
        const double distance = survey.scene().RayCast(world_from_cam.translation, ray);
        if (distance < 0) continue;
        const Eigen::Vector3d hit = world_from_cam.translation + distance * ray;
        double nearest = 1e9;
        for (const Eigen::Vector3f& point : cloud.points) nearest = std::min(nearest, (point.cast<double>() - hit).norm());
        ++hits;
        beyond += std::abs(hit.x()) > half_x || std::abs(hit.y()) > half_y;
        worst = std::max(worst, nearest);
      }
    }
  }
  INFO(hits << " hits, " << beyond << " beyond the surveyed area, farthest from a ground-truth point " << worst << " m");
  CHECK(hits > 50);
  CHECK(beyond > 10);
  CHECK(worst < 6.0);
}

TEST_CASE("recorded attitude: yaw is the heading the image top faces, pitch that of the optical axis") {
  for (const double noise : {0.0, 3.0}) {
    SurveyOptions options = SurveyOptions::Preset("tiny", 7);
    for (FlightSpec& flight : options.flights) flight.heading_noise_deg = noise;
    const SyntheticSurvey survey = SyntheticSurvey::Make(options);
    std::vector<double> yaw_errors;
    for (const SurveyImage& image : survey.images()) {
      const Eigen::Vector3d& attitude = image.attitude_deg;
      REQUIRE(attitude[0] == 0.0);
      REQUIRE(attitude[2] >= 0.0);
      REQUIRE(attitude[2] < 360.0);
      const FlightSpec& flight = options.flights[image.flight];
      const double expected_pitch = flight.pattern == FlightPattern::kLawnmower ? -90.0 : -(90.0 - flight.pitch_deg);
      REQUIRE(attitude[1] == Approx(expected_pitch).margin(1e-6));
      // A ground point ahead along the recorded heading, 20 m out from below the camera's footprint
      // centre, images straight above the principal point's column (on the image's top half).
      const Eigen::Vector3d center = image.cam_from_world.Inverse().translation;
      const Eigen::Vector3d axis = image.cam_from_world.rotation.conjugate() * Eigen::Vector3d::UnitZ();
      const Eigen::Vector3d footprint = center - center.z() / axis.z() * axis;
      const double yaw = attitude[2] * M_PI / 180.0;
      const Eigen::Vector3d ahead = footprint + 20.0 * Eigen::Vector3d(std::sin(yaw), std::cos(yaw), 0.0);
      const Eigen::Vector2d pixel = survey.camera().ImgFromCam(image.cam_from_world * ahead);
      const Eigen::Vector2d principal = survey.camera().ImgFromCam(image.cam_from_world * footprint);
      const Eigen::Vector2d up = pixel - principal;
      REQUIRE(up.y() < 0);
      yaw_errors.push_back(std::atan2(up.x(), -up.y()) * 180.0 / M_PI);
    }
    double rms = 0;
    for (const double e : yaw_errors) rms += e * e;
    rms = std::sqrt(rms / yaw_errors.size());
    if (noise == 0.0) {
      // Exact for nadir views; an oblique view's perspective bends the image of a line off-axis a little.
      REQUIRE(rms < 0.5);
    } else {
      REQUIRE(rms == Approx(3.0).epsilon(0.4));
    }
  }
  // The attitude reaches the collection (and so the manifest and the feature store).
  const SyntheticSurvey survey = SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 7));
  const ImageCollection collection = survey.Collection();
  REQUIRE(collection.Image(3).attitude_deg.has_value());
  REQUIRE(*collection.Image(3).attitude_deg == survey.images()[3].attitude_deg);
  FlightSpec bad = SurveyOptions::Preset("tiny", 7).flights[0];
  bad.heading_noise_deg = -1;
  REQUIRE_THROWS_WITH(bad.Check(), Contains("heading noise"));
}
