// Georeferenced exports: UTM zones, the ENU -> CRS map through PROJ checked against properties of
// the Transverse Mercator projection (false easting on the central meridian, its 0.9996 scale, the
// meridian convergence, the Earth's curvature in the heights), LAS 1.4 and double PLY round trips
// of every field, and COLMAP / LAS exports of a constructed reconstruction in UTM.
#include <cmath>
#include <fstream>
#include <random>

#include <catch2/catch.hpp>

#include "g3ar/core/geodesy.h"
#include "g3ar/io/colmap_text.h"
#include "g3ar/io/crs.h"
#include "g3ar/io/exports.h"
#include "g3ar/io/las.h"
#include "test_utils.h"

using namespace g3ar;
namespace fs = std::filesystem;

namespace {
constexpr double kPi = 3.14159265358979323846;
}

TEST_CASE("UTM zones: the standard 6-degree zones, both hemispheres, Norway and Svalbard") {
  REQUIRE(UtmEpsgCode(41.03, -83.3) == 32617);   // Ohio
  REQUIRE(UtmEpsgCode(-33.9, 18.4) == 32734);    // Cape Town
  REQUIRE(UtmEpsgCode(0.0, -180.0) == 32601);
  REQUIRE(UtmEpsgCode(0.0, 180.0) == 32601);     // the same meridian
  REQUIRE(UtmEpsgCode(10.0, 179.9) == 32660);
  REQUIRE(UtmEpsgCode(60.0, 5.0) == 32632);      // Bergen lies in 31V by longitude
  REQUIRE(UtmEpsgCode(50.0, 5.0) == 32631);
  REQUIRE(UtmEpsgCode(78.0, 15.0) == 32633);     // Svalbard
  REQUIRE(UtmEpsgCode(78.0, 8.0) == 32631);
  REQUIRE_THROWS_WITH(UtmEpsgCode(85.0, 0.0), Catch::Contains("outside UTM"));
  REQUIRE_THROWS_WITH(UtmEpsgCode(std::nan(""), 0.0), Catch::Contains("not finite"));
}

TEST_CASE("ENU to UTM: false easting on the central meridian, scale 0.9996, curvature in the heights") {
  // An origin on zone 17's central meridian (81 W), 100 m above mean sea level.
  const CrsTransform utm(Eigen::Vector3d(45.0, -81.0, 100.0), "utm");
  REQUIRE(utm.definition() == "EPSG:32617+5773");
  REQUIRE(utm.horizontal_epsg() == 32617);
  REQUIRE_THAT(utm.name(), Catch::Contains("UTM zone 17N") && Catch::Contains("EGM96"));
  REQUIRE(utm.wkt1().rfind("COMPD_CS[", 0) == 0);
  REQUIRE_THAT(utm.wkt2(), Catch::Contains("EPSG\",32617"));
  REQUIRE(!utm.ballpark_heights());
  const Eigen::Vector3d o = utm.FromEnu(Eigen::Vector3d::Zero());
  REQUIRE(o.x() == Approx(500000.0).margin(1e-6));
  REQUIRE(o.z() == Approx(100.0).margin(1e-6));  // mean sea level heights pass through
  // 1 km north along the meridian, 100 m up: 0.9996 R / (R + 100) km of northing (R the
  // meridian's radius of curvature at 45 degrees, 6,367 km), no easting; the tangent plane lies
  // 1000^2 / (2 R) = 7.8 cm above the ellipsoid there.
  const Eigen::Vector3d n = utm.FromEnu(Eigen::Vector3d(0, 1000, 0));
  REQUIRE(n.x() == Approx(500000.0).margin(1e-3));
  REQUIRE((n.y() - o.y()) / 1000.0 == Approx(0.9996 * 6.367e6 / (6.367e6 + 100.0)).epsilon(1e-6));
  REQUIRE(n.z() - 100.0 == Approx(1000.0 * 1000.0 / (2 * 6.371e6)).margin(0.004));
  // A projected CRS without heights gets mean sea level heights, and the same positions.
  const CrsTransform bare(Eigen::Vector3d(45.0, -81.0, 100.0), "EPSG:32617");
  REQUIRE(bare.definition() == "EPSG:32617+5773");
  REQUIRE((bare.FromEnu(Eigen::Vector3d(300, -200, 40)) - utm.FromEnu(Eigen::Vector3d(300, -200, 40))).norm() < 1e-9);
  // What cannot hold a camera pose, or does not exist.
  REQUIRE_THROWS_WITH(CrsTransform(Eigen::Vector3d(45, -81, 0), "EPSG:4326"), Catch::Contains("not a projected CRS"));
  REQUIRE_THROWS_WITH(CrsTransform(Eigen::Vector3d(45, -81, 0), "EPSG:999999"), Catch::Contains("does not know"));
  REQUIRE_THROWS_WITH(CrsTransform(Eigen::Vector3d(45, -81, 0), "mercator"), Catch::Contains("enu, utm or EPSG"));
  // New York Long Island in US survey feet: the similarity and LAS's millimetres are metric.
  REQUIRE_THROWS_WITH(CrsTransform(Eigen::Vector3d(40.7, -73.9, 0), "EPSG:2263"), Catch::Contains("axes in"));
  // Beyond UTM's latitudes a polar CRS still works (Antarctic Polar Stereographic, true scale at
  // 71 S): 1 km of northing in the tangent plane is about 1 km of map distance.
  REQUIRE_THROWS_WITH(CrsTransform(Eigen::Vector3d(-85, 10, 0), "utm"), Catch::Contains("outside UTM"));
  const CrsTransform polar(Eigen::Vector3d(-85, 10, 0), "EPSG:3031");
  REQUIRE(polar.definition() == "EPSG:3031+5773");
  const double step = (polar.FromEnu(Eigen::Vector3d(0, 1000, 0)) - polar.FromEnu(Eigen::Vector3d::Zero())).norm();
  REQUIRE(step == Approx(1000.0).epsilon(0.03));
  REQUIRE_THROWS_WITH(CrsTransform(Eigen::Vector3d(std::nan(""), -81, 0), "utm"), Catch::Contains("not a position"));
  REQUIRE_THROWS_WITH(utm.FromEnu(Eigen::Vector3d(std::nan(""), 0, 0)), Catch::Contains("non-finite"));
}

TEST_CASE("the similarity closest to UTM over a survey: the meridian convergence, residuals of curvature") {
  // odm_seneca's origin, 2.3 degrees west of zone 17's central meridian.
  const double lat = 41.0347606, lon = -83.3054654;
  const CrsTransform utm(Eigen::Vector3d(lat, lon, 280.0), "utm");
  std::vector<Eigen::Vector3d> samples;
  for (int i = -5; i <= 5; ++i) {
    for (int j = -5; j <= 5; ++j) samples.emplace_back(60.0 * i, 60.0 * j, (i * j) % 3);  // 600 m x 600 m
  }
  const CrsSimilarity fit = FitCrsSimilarity(utm, samples);
  REQUIRE(fit.num_samples == samples.size());
  REQUIRE(fit.rms_m < 0.02);
  REQUIRE(fit.max_m < 0.05);  // 300 m to the corners' 424 m: 1.4 cm of curvature
  REQUIRE(fit.max_m > 1e-4);  // but not zero: a plane is not the ellipsoid
  // Grid north turns from true north by the convergence gamma = atan(tan(dlon) sin(lat)): west of
  // the central meridian (gamma < 0) true north points east of grid north, so the ENU axes turn
  // by gamma.
  const double dlon = (lon + 81.0) * kPi / 180.0;
  const double gamma = std::atan(std::tan(dlon) * std::sin(lat * kPi / 180.0));
  const Eigen::Matrix3d r = fit.crs_from_world.rotation.toRotationMatrix();
  REQUIRE(gamma < -0.02);
  REQUIRE(std::atan2(r(1, 0), r(0, 0)) == Approx(gamma).margin(2e-4));
  // The point scale factor k = 0.9996 / sqrt(1 - (cos(lat) sin(dlon))^2) (spherical approximation),
  // times R / (R + h) for a survey 280 m above the ellipsoid's sea level.
  const double b = std::cos(lat * kPi / 180.0) * std::sin(dlon);
  REQUIRE(fit.crs_from_world.scale == Approx(0.9996 / std::sqrt(1 - b * b) * 6.37e6 / (6.37e6 + 280.0)).epsilon(1e-5));
  for (const Eigen::Vector3d& s : samples) {
    REQUIRE((fit.crs_from_world * s - utm.FromEnu(s)).norm() <= fit.max_m + 1e-9);
  }
  REQUIRE_THROWS_WITH(FitCrsSimilarity(utm, {Eigen::Vector3d::Zero()}), Catch::Contains("at least 3"));
}

TEST_CASE("LAS 1.4 round trip: header, WKT record, millimetre coordinates, colours") {
  const fs::path root = testing::FreshTempDir("las");
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> d(0.0, 1.0);
  LasCloud cloud;
  for (int k = 0; k < 1000; ++k) {
    cloud.points.emplace_back(306000.0 + 600 * d(rng), 4545000.0 + 600 * d(rng), 250.0 + 40 * d(rng));
    cloud.colors.emplace_back(static_cast<uint8_t>(k % 256), static_cast<uint8_t>((3 * k) % 256), 255);
  }
  cloud.wkt = CrsTransform(Eigen::Vector3d(41.03, -83.3, 280.0), "utm").wkt1();
  WriteLas(root / "cloud.las", cloud);
  REQUIRE(fs::file_size(root / "cloud.las") == 375 + 54 + cloud.wkt.size() + 1 + 36 * 1000);
  LasHeader header;
  const LasCloud back = ReadLas(root / "cloud.las", &header);
  REQUIRE(header.version_major == 1);
  REQUIRE(header.version_minor == 4);
  REQUIRE(header.point_format == 7);
  REQUIRE(header.global_encoding == 16);  // the CRS is WKT
  REQUIRE(header.num_points == 1000);
  REQUIRE(header.scale == Eigen::Vector3d::Constant(0.001));
  REQUIRE(header.generating_software.rfind("g3ar ", 0) == 0);
  REQUIRE(back.wkt == cloud.wkt);
  REQUIRE(back.colors == cloud.colors);
  // The header's bounds are those of the stored (millimetre) coordinates, as the spec asks.
  Eigen::Vector3d min = back.points[0], max = back.points[0], input_min = cloud.points[0];
  for (size_t k = 0; k < cloud.points.size(); ++k) {
    REQUIRE((back.points[k] - cloud.points[k]).cwiseAbs().maxCoeff() <= 0.0005 + 1e-9);
    min = min.cwiseMin(back.points[k]);
    max = max.cwiseMax(back.points[k]);
    input_min = input_min.cwiseMin(cloud.points[k]);
  }
  REQUIRE(header.min == min);
  REQUIRE(header.max == max);
  REQUIRE(header.min != input_min);  // random coordinates are not whole millimetres
  REQUIRE(header.offset == input_min.array().floor().matrix());
  // Bad input: a cloud too wide for int32 millimetres, a NaN, mismatched colours, a truncated file.
  LasCloud wide;
  wide.points = {Eigen::Vector3d::Zero(), Eigen::Vector3d(3e6, 0, 0)};
  wide.colors.resize(2, Eigen::Matrix<uint8_t, 3, 1>::Zero());
  REQUIRE_THROWS_WITH(WriteLas(root / "wide.las", wide), Catch::Contains("too wide"));
  wide.points[1] = Eigen::Vector3d(std::nan(""), 0, 0);
  REQUIRE_THROWS_WITH(WriteLas(root / "wide.las", wide), Catch::Contains("not finite"));
  wide.colors.pop_back();
  REQUIRE_THROWS_WITH(WriteLas(root / "wide.las", wide), Catch::Contains("colours"));
  REQUIRE(!fs::exists(root / "wide.las"));
  fs::resize_file(root / "cloud.las", fs::file_size(root / "cloud.las") - 40);
  REQUIRE_THROWS_WITH(ReadLas(root / "cloud.las"), Catch::Contains("announces 1000 points"));
  std::ofstream(root / "not.las") << "not a las file";
  REQUIRE_THROWS_WITH(ReadLas(root / "not.las"), Catch::Contains("not a LAS file"));
}

// A float holds 4,545,177 m only to 0.5 m: projected coordinates need doubles.
TEST_CASE("PLY with double coordinates keeps projected positions bit for bit") {
  const fs::path root = testing::FreshTempDir("ply_double");
  PointCloud cloud;
  cloud.precise_points = {Eigen::Vector3d(306201.4132, 4545176.3525, 283.8), Eigen::Vector3d(306202.001, 4545177.002, 284.003)};
  for (const Eigen::Vector3d& p : cloud.precise_points) cloud.points.push_back(p.cast<float>());
  cloud.colors = {{1, 2, 3}, {4, 5, 6}};
  cloud.confidence = {0.5f, 0.25f};
  WritePly(root / "utm.ply", cloud);
  const PointCloud back = ReadPly(root / "utm.ply");
  REQUIRE(back.precise_points == cloud.precise_points);  // bit for bit
  REQUIRE(back.colors == cloud.colors);
  REQUIRE(back.confidence == cloud.confidence);
}

TEST_CASE("COLMAP, PLY and LAS exports of a component in UTM (LAS needs a CRS, nerfstudio refuses one)") {
  const fs::path root = testing::FreshTempDir("utm_exports");
  const Eigen::Vector3d origin(41.0347606, -83.3054654, 280.0);
  std::vector<ImageInfo> infos(4);
  for (int k = 0; k < 4; ++k) {
    infos[k].name = std::to_string(k) + ".jpg";
    infos[k].sequence_id = 0;
    infos[k].frame = k;
  }
  const ImageCollection images = ImageCollection::FromImages(infos, {""}, root / "images");
  Reconstruction r;
  r.components.resize(1);
  for (image_t i = 0; i < 4; ++i) {
    RegisteredImage image;
    image.image_id = i;
    image.camera = Camera::FromFieldOfView(800, 600, 60.0);
    // Nadir cameras 100 m up along a 300 m line: camera z down, x east.
    const Eigen::Matrix3d world_from_cam = (Eigen::Matrix3d() << 1, 0, 0, 0, -1, 0, 0, 0, -1).finished();
    const Eigen::Vector3d centre(100.0 * i, 20.0 * (i % 2), 100.0);
    image.cam_from_world = Rigid3d(Eigen::Quaterniond(world_from_cam.transpose()), -world_from_cam.transpose() * centre);
    r.images.push_back(image);
  }
  r.points.resize(3, 3);
  r.points << 0.f, 0.f, 0.f, 150.f, 10.f, 2.f, 300.f, -20.f, 1.f;
  r.colors.resize(3, 3);
  r.colors << 10, 20, 30, 40, 50, 60, 70, 80, 90;
  r.point_confidence = Eigen::VectorXf::Ones(3);
  r.point_image = {0, 1, 2};
  r.point_component = {0, 0, 0};
  SparsePoint sparse;
  sparse.position = Eigen::Vector3d(150, 10, 2);
  sparse.track = {{0, 0, Eigen::Vector2f(1, 2)}, {1, 0, Eigen::Vector2f(3, 4)}};
  r.sparse_points.push_back(sparse);

  const CrsTransform utm(origin, "utm");
  ExportCrs crs{&utm, FitCrsSimilarity(utm, ComponentSamples(r, 0))};
  REQUIRE(crs.similarity.num_samples == 4 + 1 + 3);
  ExportReconstruction(ExportFormat::kColmapText, root / "colmap", r, images, 0, {}, &crs);
  const ColmapModel model = ReadColmapTextModel(root / "colmap");
  REQUIRE(model.images.size() == 4);
  for (const ColmapImage& image : model.images) {
    const Eigen::Vector3d centre = image.cam_from_world.Inverse().translation;
    const Eigen::Vector3d exact = utm.FromEnu(r.images[image.image_id].ProjectionCenter());
    REQUIRE((centre - exact).norm() <= crs.similarity.max_m + 1e-6);
    REQUIRE((centre - crs.similarity.crs_from_world * r.images[image.image_id].ProjectionCenter()).norm() < 1e-6);
    REQUIRE(centre.x() > 1e5);  // eastings, not local metres
  }
  REQUIRE(model.points.size() == 1);
  REQUIRE((model.points[0].xyz - crs.similarity.crs_from_world * sparse.position).norm() < 1e-6);

  // Point clouds go point by point through the exact map.
  ExportReconstruction(ExportFormat::kPly, root / "utm.ply", r, images, 0, {}, &crs);
  ExportReconstruction(ExportFormat::kLas, root / "utm.las", r, images, 0, {}, &crs);
  const PointCloud ply = ReadPly(root / "utm.ply");
  const LasCloud las = ReadLas(root / "utm.las");
  REQUIRE(ply.precise_points.size() == 3);
  REQUIRE(las.points.size() == 3);
  REQUIRE(las.wkt == utm.wkt1());
  for (int k = 0; k < 3; ++k) {
    const Eigen::Vector3d exact = utm.FromEnu(Eigen::Vector3d(r.points.row(k).transpose().cast<double>()));
    REQUIRE((ply.precise_points[k] - exact).norm() < 1e-9);
    REQUIRE((las.points[k] - exact).cwiseAbs().maxCoeff() <= 0.0005 + 1e-9);
    REQUIRE(las.colors[k] == Eigen::Matrix<uint8_t, 3, 1>(r.colors.row(k).transpose()));
  }
  REQUIRE_THROWS_WITH(ExportReconstruction(ExportFormat::kLas, root / "local.las", r, images, 0),
                      Catch::Contains("LAS exports are georeferenced"));
  REQUIRE_THROWS_WITH(ExportReconstruction(ExportFormat::kNerfstudio, root / "t.json", r, images, 0, {}, &crs),
                      Catch::Contains("local frame"));
  REQUIRE(!fs::exists(root / "local.las"));
}
