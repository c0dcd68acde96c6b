#include <random>

#include <catch2/catch.hpp>

#include "g3ar/core/rigid3.h"
#include "g3ar/core/sim3.h"
#include "test_utils.h"

using namespace g3ar;
using Catch::Matchers::Contains;

TEST_CASE("Rigid3d composes right to left and inverts") {
  std::mt19937_64 rng(1);
  const Rigid3d b_from_a(testing::RandomRotation(rng), Eigen::Vector3d(1, -2, 3));
  const Rigid3d c_from_b(testing::RandomRotation(rng), Eigen::Vector3d(-4, 0.5, 2));
  const Eigen::Vector3d x_a(0.3, -0.7, 5.0);
  const Rigid3d c_from_a = c_from_b * b_from_a;
  REQUIRE((c_from_a * x_a - c_from_b * (b_from_a * x_a)).norm() < 1e-12);
  REQUIRE((b_from_a.Inverse() * (b_from_a * x_a) - x_a).norm() < 1e-12);
  REQUIRE((b_from_a.ToMatrix() * b_from_a.Inverse().ToMatrix() - Eigen::Matrix4d::Identity())
              .norm() < 1e-12);
}

TEST_CASE("Rigid3d matrix round trip and validation") {
  std::mt19937_64 rng(2);
  const Rigid3d transform(testing::RandomRotation(rng), Eigen::Vector3d(7, 8, 9));
  const Rigid3d from4 = Rigid3d::FromMatrix(transform.ToMatrix());
  const Rigid3d from34 = Rigid3d::FromMatrix(transform.ToMatrix3x4());
  REQUIRE(testing::RotationErrorDeg(from4.rotation, transform.rotation) < 1e-9);
  REQUIRE((from34.translation - transform.translation).norm() < 1e-12);

  Eigen::Matrix4d scaled = transform.ToMatrix();
  scaled.topLeftCorner<3, 3>() *= 2.0;
  REQUIRE_THROWS_WITH(Rigid3d::FromMatrix(scaled), Contains("not a rotation"));
  Eigen::Matrix4d bad_last_row = transform.ToMatrix();
  bad_last_row(3, 0) = 1;
  REQUIRE_THROWS_WITH(Rigid3d::FromMatrix(bad_last_row), Contains("last row"));
  REQUIRE_THROWS_WITH(Rigid3d::FromMatrix(Eigen::MatrixXd::Identity(3, 3)), Contains("3x4 or 4x4"));
}

TEST_CASE("quaternion conventions: wxyz for files, xyzw for VGGT pose encodings") {
  // 90 degrees about z.
  const Eigen::Quaterniond q(Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ()));
  const Eigen::Vector4d wxyz = QuaternionToWxyz(q);
  const Eigen::Vector4d xyzw = QuaternionToXyzw(q);
  REQUIRE(wxyz[0] == Approx(std::sqrt(0.5)));
  REQUIRE(wxyz[3] == Approx(std::sqrt(0.5)));
  REQUIRE(xyzw[3] == Approx(std::sqrt(0.5)));
  REQUIRE(xyzw[2] == Approx(std::sqrt(0.5)));
  REQUIRE(QuaternionFromXyzw(xyzw).angularDistance(q) < 1e-12);
  REQUIRE(QuaternionFromWxyz(wxyz).angularDistance(q) < 1e-12);
  const Eigen::Vector3d x = Rigid3d(q, Eigen::Vector3d::Zero()) * Eigen::Vector3d::UnitX();
  REQUIRE((x - Eigen::Vector3d::UnitY()).norm() < 1e-12);
  REQUIRE_THROWS_WITH(QuaternionFromWxyz(Eigen::Vector4d::Zero()), Contains("zero norm"));
}

TEST_CASE("Sim3d composition, inverse, matrices and point arrays") {
  std::mt19937_64 rng(3);
  const Sim3d b_from_a = testing::RandomSim3(rng);
  const Sim3d c_from_b = testing::RandomSim3(rng);
  const Eigen::Vector3d x_a(1.5, -2.5, 0.25);
  REQUIRE(((c_from_b * b_from_a) * x_a - c_from_b * (b_from_a * x_a)).norm() < 1e-9);
  REQUIRE((b_from_a.Inverse() * (b_from_a * x_a) - x_a).norm() < 1e-9);
  REQUIRE((b_from_a * b_from_a.Inverse()).scale == Approx(1.0).epsilon(1e-12));

  const Sim3d round_trip = Sim3d::FromMatrix(b_from_a.ToMatrix());
  REQUIRE(round_trip.scale == Approx(b_from_a.scale).epsilon(1e-12));
  REQUIRE(testing::RotationErrorDeg(round_trip.rotation, b_from_a.rotation) < 1e-9);
  REQUIRE((round_trip.translation - b_from_a.translation).norm() < 1e-12);

  Eigen::MatrixX3d points(3, 3);
  points << 1, 2, 3, -1, 0, 4, 0.5, 0.5, 0.5;
  const Eigen::MatrixX3d transformed = b_from_a.TransformPoints(points);
  for (int i = 0; i < 3; ++i) {
    REQUIRE((transformed.row(i).transpose() - b_from_a * Eigen::Vector3d(points.row(i).transpose()))
                .norm() < 1e-12);
  }
  REQUIRE_THROWS_WITH(Sim3d(-1.0, Eigen::Quaterniond::Identity(), Eigen::Vector3d::Zero()),
                      Contains("scale must be finite and > 0"));
  Eigen::Matrix4d reflection = Eigen::Matrix4d::Identity();
  reflection(0, 0) = -1;
  REQUIRE_THROWS_WITH(Sim3d::FromMatrix(reflection), Contains("positive determinant"));
}

TEST_CASE("Sim3d maps camera poses: rotation and centre follow, pose stays rigid") {
  std::mt19937_64 rng(4);
  const Sim3d world_from_chunk = testing::RandomSim3(rng);
  const Rigid3d cam_from_chunk(testing::RandomRotation(rng), Eigen::Vector3d(0.1, 0.2, 0.3));
  const Rigid3d cam_from_world = world_from_chunk.TransformCameraPose(cam_from_chunk);
  const Eigen::Vector3d center_chunk = cam_from_chunk.Inverse().translation;
  const Eigen::Vector3d center_world = cam_from_world.Inverse().translation;
  REQUIRE((center_world - world_from_chunk * center_chunk).norm() < 1e-9);
  // A point seen along the optical axis stays on it.
  const Eigen::Vector3d point_chunk = cam_from_chunk.Inverse() * Eigen::Vector3d(0, 0, 2.0);
  const Eigen::Vector3d in_cam = cam_from_world * (world_from_chunk * point_chunk);
  REQUIRE(in_cam.head<2>().norm() < 1e-9);
  REQUIRE(in_cam.z() == Approx(2.0 * world_from_chunk.scale));
}
