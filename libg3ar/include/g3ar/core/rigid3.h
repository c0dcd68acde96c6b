// Rigid transform b_from_a: x_b = R * x_a + t. Composition reads right to left:
// c_from_a = c_from_b * b_from_a.
//
// Quaternion convention (everywhere in g3ar): Hamilton, unit, stored in an Eigen::Quaterniond.
// Files and COLMAP exports write it as (qw, qx, qy, qz); VGGT-style pose encodings use
// (qx, qy, qz, qw) and are converted with QuaternionFromXyzw / QuaternionToXyzw.
#pragma once

#include <ostream>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace g3ar {

using Matrix3x4d = Eigen::Matrix<double, 3, 4>;

// Builds a quaternion from (w, x, y, z) or (x, y, z, w) coefficients, normalising it.
Eigen::Quaterniond QuaternionFromWxyz(const Eigen::Vector4d& wxyz);
Eigen::Quaterniond QuaternionFromXyzw(const Eigen::Vector4d& xyzw);
Eigen::Vector4d QuaternionToWxyz(const Eigen::Quaterniond& q);
Eigen::Vector4d QuaternionToXyzw(const Eigen::Quaterniond& q);

// Projects a near-rotation matrix (orthonormality error allowed by `tolerance` in Frobenius
// norm) onto SO(3); throws std::invalid_argument when it is not close to a rotation.
Eigen::Matrix3d ProjectToRotation(const Eigen::Matrix3d& matrix, double tolerance = 1e-6);

struct Rigid3d {
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();

  Rigid3d() = default;
  Rigid3d(const Eigen::Quaterniond& rotation, const Eigen::Vector3d& translation)
      : rotation(rotation.normalized()), translation(translation) {}

  // [R | t] as 3x4 and as homogeneous 4x4.
  Matrix3x4d ToMatrix3x4() const;
  Eigen::Matrix4d ToMatrix() const;
  // Accepts 3x4 or 4x4 (last row must be 0 0 0 1); R must be a rotation.
  static Rigid3d FromMatrix(const Eigen::MatrixXd& matrix);

  // a_from_b. For a pose cam_from_world, Inverse().translation is the camera centre in world.
  Rigid3d Inverse() const;

  Eigen::Vector3d operator*(const Eigen::Vector3d& x) const { return rotation * x + translation; }
  Rigid3d operator*(const Rigid3d& b_from_a) const {
    return Rigid3d(rotation * b_from_a.rotation, rotation * b_from_a.translation + translation);
  }
  // Applies to N points stored as rows (N x 3).
  Eigen::MatrixX3d TransformPoints(const Eigen::MatrixX3d& points) const;
};

std::ostream& operator<<(std::ostream& stream, const Rigid3d& transform);

// Angle in radians of the rotation R_a^T R_b.
double RotationAngleBetween(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b);

}  // namespace g3ar
