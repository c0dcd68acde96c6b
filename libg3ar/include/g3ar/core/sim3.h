// Similarity transform b_from_a: x_b = s * R * x_a + t (s > 0), the frame change between chunks
// whose neural predictions have arbitrary scale. Same naming and composition rules as Rigid3d.
#pragma once

#include <ostream>

#include "g3ar/core/rigid3.h"

namespace g3ar {

struct Sim3d {
  double scale = 1.0;
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();

  Sim3d() = default;
  Sim3d(double scale, const Eigen::Quaterniond& rotation, const Eigen::Vector3d& translation);
  explicit Sim3d(const Rigid3d& rigid)
      : scale(1.0), rotation(rigid.rotation), translation(rigid.translation) {}

  // [sR | t] as 3x4 and homogeneous 4x4.
  Matrix3x4d ToMatrix3x4() const;
  Eigen::Matrix4d ToMatrix() const;
  // Accepts 3x4 or 4x4 [sR | t]; s is the cube root of det(sR), which must be positive.
  static Sim3d FromMatrix(const Eigen::MatrixXd& matrix);

  Sim3d Inverse() const;

  Eigen::Vector3d operator*(const Eigen::Vector3d& x) const {
    return scale * (rotation * x) + translation;
  }
  Sim3d operator*(const Sim3d& b_from_a) const {
    return Sim3d(scale * b_from_a.scale, rotation * b_from_a.rotation,
                 scale * (rotation * b_from_a.translation) + translation);
  }
  Eigen::MatrixX3d TransformPoints(const Eigen::MatrixX3d& points) const;

  // Maps a camera pose cam_from_a (rigid, in frame a's units) through this b_from_a to
  // cam_from_b: rotation and camera centre follow the similarity, the pose stays rigid.
  Rigid3d TransformCameraPose(const Rigid3d& cam_from_a) const;
};

std::ostream& operator<<(std::ostream& stream, const Sim3d& transform);

}  // namespace g3ar
