#include <cmath>
#include <limits>
#include <random>

#include <catch2/catch.hpp>

#include "g3ar/estimators/triangulation.h"
#include "test_utils.h"

namespace g3ar {
namespace {

// Cameras on a line 2 m apart at height 20, all looking down at the origin's area.
std::vector<Rigid3d> LineOfCameras(int count) {
  const Eigen::Matrix3d R = Eigen::Vector3d(1, -1, -1).asDiagonal();
  std::vector<Rigid3d> poses;
  for (int k = 0; k < count; ++k) poses.emplace_back(Eigen::Quaterniond(R), -R * Eigen::Vector3d(2.0 * k, 0, 20));
  return poses;
}

}  // namespace

TEST_CASE("robust triangulation ignores a wrong observation and reports the angle", "[triangulation]") {
  const Camera camera = Camera::FromFieldOfView(1000, 800, 60.0);
  const std::vector<Rigid3d> poses = LineOfCameras(6);
  const Eigen::Vector3d X(4.0, 1.5, 0.7);
  std::vector<TriangulationView> views;
  for (const Rigid3d& pose : poses) views.push_back({&camera, &pose, camera.ImgFromCam(pose * X)});
  views[2].pixel += Eigen::Vector2d(40, -25);  // a wrong match
  views[4].pixel += Eigen::Vector2d(0.3, -0.2);

  const std::optional<TriangulatedPoint> point = TriangulateRobust(views);
  REQUIRE(point);
  CHECK((point->position - X).norm() < 0.02);
  CHECK(point->num_inliers == 5);
  CHECK(point->inlier == std::vector<uint8_t>{1, 1, 0, 1, 1, 1});
  // The widest rays: cameras 0 and 5, 10 m apart, 20 m above the point's neighbourhood.
  const double expected = RayAngle(X, poses[0].Inverse().translation, poses[5].Inverse().translation) * 180 / M_PI;
  CHECK(point->max_angle_deg == Approx(expected).epsilon(1e-3));
  CHECK(point->mean_error_px < 0.2);
}

TEST_CASE("robust triangulation refuses too narrow rays, points behind cameras and NaN pixels", "[triangulation]") {
  const Camera camera = Camera::FromFieldOfView(1000, 800, 60.0);
  const std::vector<Rigid3d> poses = LineOfCameras(2);
  const Eigen::Vector3d X(1.0, 0.5, 0.0);
  std::vector<TriangulationView> views;
  for (const Rigid3d& pose : poses) views.push_back({&camera, &pose, camera.ImgFromCam(pose * X)});
  TriangulationOptions options;
  // 2 m baseline at 20 m: about 5.7 degrees.
  options.min_angle_deg = 10;
  CHECK_FALSE(TriangulateRobust(views, options));
  options.min_angle_deg = 1.5;
  CHECK(TriangulateRobust(views, options));

  // A point behind both cameras projects onto the same pixels but is never accepted.
  const Eigen::Vector3d behind(1.0, 0.5, 40.0 + 1e-3);
  CHECK(std::isinf(ReprojectionError(camera, poses[0], behind, views[0].pixel)));

  views[1].pixel = Eigen::Vector2d(std::numeric_limits<double>::quiet_NaN(), 3);
  CHECK_FALSE(TriangulateRobust(views, options));
  CHECK(std::isinf(ReprojectionError(camera, poses[0], X, views[1].pixel)));
  CHECK_FALSE(TriangulateRobust({views[0]}, options));

  TriangulationView missing;
  CHECK_THROWS_WITH(TriangulateRobust({views[0], missing}, options), Catch::Contains("has no camera or pose"));
  CHECK_THROWS_WITH(TriangulateDlt({poses[0].ToMatrix3x4()}, {Eigen::Vector2d::Zero()}),
                    Catch::Contains("two or more views"));
}

TEST_CASE("a point refined alone reaches the least-squares optimum, robustly with a wrong view", "[triangulation]") {
  Camera camera = Camera::FromFieldOfView(1000, 800, 60.0);
  camera.k1 = -0.08;  // the DLT works on undistorted rays; the refinement on the pixels themselves
  const std::vector<Rigid3d> poses = LineOfCameras(8);
  const Eigen::Vector3d X(6.0, 4.5, -3.0);
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0, 0.7);
  std::vector<TriangulationView> views;
  for (const Rigid3d& pose : poses) {
    views.push_back({&camera, &pose, camera.ImgFromCam(pose * X) + testing::Draw2(noise, rng)});
  }
  const auto cost = [&](const Eigen::Vector3d& point) {
    double sum = 0;
    for (const TriangulationView& view : views) {
      sum += std::pow(ReprojectionError(camera, *view.cam_from_world, point, view.pixel), 2);
    }
    return sum;
  };
  // Started half a metre off, it ends where the squared cost is least: no nearby point is lower
  // (0.7 px of noise on rays 14 m apart at 23 m leave that optimum some centimetres from X).
  Eigen::Vector3d point = X + Eigen::Vector3d(0.3, -0.2, 0.35);
  REQUIRE(RefinePoint(views, &point));
  CHECK((point - X).norm() < 0.15);
  for (int axis = 0; axis < 3; ++axis) {
    for (const double step : {-1e-3, 1e-3}) {
      Eigen::Vector3d moved = point;
      moved(axis) += step;
      CHECK(cost(moved) > cost(point));
    }
  }
  // A wrong view pulls the least-squares point away; the Cauchy loss keeps it near the optimum
  // of the seven right views.
  std::vector<TriangulationView> right = views;
  right.erase(right.begin() + 3);
  Eigen::Vector3d clean = X;
  REQUIRE(RefinePoint(right, &clean, 10, 0.0));
  views[3].pixel += Eigen::Vector2d(60, -45);
  Eigen::Vector3d squared = X, robust = X;
  REQUIRE(RefinePoint(views, &squared, 10, 0.0));
  REQUIRE(RefinePoint(views, &robust, 10, 1.0));
  INFO("squared " << (squared - clean).norm() << " m, robust " << (robust - clean).norm() << " m off");
  CHECK((squared - clean).norm() > 0.3);
  CHECK((robust - clean).norm() < 0.05);
  // Behind a camera, not finite or one view: false, the point as it was.
  Eigen::Vector3d behind(6.0, 4.5, 40.0);
  CHECK_FALSE(RefinePoint(views, &behind));
  CHECK(behind == Eigen::Vector3d(6.0, 4.5, 40.0));
  Eigen::Vector3d nan = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  CHECK_FALSE(RefinePoint(views, &nan));
  Eigen::Vector3d one = X;
  CHECK_FALSE(RefinePoint({views[0]}, &one));
  CHECK_THROWS_WITH(RefinePoint({views[0], TriangulationView{}}, &one), Catch::Contains("has no camera or pose"));
}

}  // namespace g3ar
