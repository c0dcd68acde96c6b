#include "g3ar/core/sim3.h"

#include <cmath>

#include "g3ar/core/error.h"

namespace g3ar {

Sim3d::Sim3d(double scale, const Eigen::Quaterniond& rotation, const Eigen::Vector3d& translation)
    : scale(scale), rotation(rotation.normalized()), translation(translation) {
  G3AR_CHECK_ARG(std::isfinite(scale) && scale > 0, "Sim3d scale must be finite and > 0, got {}",
                 scale);
}

Matrix3x4d Sim3d::ToMatrix3x4() const {
  Matrix3x4d m;
  m.leftCols<3>() = scale * rotation.toRotationMatrix();
  m.col(3) = translation;
  return m;
}

Eigen::Matrix4d Sim3d::ToMatrix() const {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topRows<3>() = ToMatrix3x4();
  return m;
}

Sim3d Sim3d::FromMatrix(const Eigen::MatrixXd& matrix) {
  G3AR_CHECK_ARG((matrix.rows() == 3 || matrix.rows() == 4) && matrix.cols() == 4,
                 "expected a 3x4 or 4x4 matrix, got {}x{}", matrix.rows(), matrix.cols());
  G3AR_CHECK_ARG(matrix.allFinite(), "transform matrix has non-finite entries");
  const Eigen::Matrix3d scaled_rotation = matrix.topLeftCorner<3, 3>();
  const double det = scaled_rotation.determinant();
  G3AR_CHECK_ARG(det > 0, "the 3x3 block of a Sim3 must have positive determinant, got {}", det);
  const double scale = std::cbrt(det);
  const Rigid3d rigid = Rigid3d::FromMatrix(
      (Eigen::MatrixXd(matrix.rows(), 4) << scaled_rotation / scale,
       matrix.topRightCorner<3, 1>(), matrix.bottomRows(matrix.rows() - 3))
          .finished());
  return Sim3d(scale, rigid.rotation, rigid.translation);
}

Sim3d Sim3d::Inverse() const {
  const Eigen::Quaterniond inverse_rotation = rotation.conjugate();
  return Sim3d(1.0 / scale, inverse_rotation, -(inverse_rotation * translation) / scale);
}

Eigen::MatrixX3d Sim3d::TransformPoints(const Eigen::MatrixX3d& points) const {
  Eigen::MatrixX3d out = points * (scale * rotation.toRotationMatrix()).transpose();
  out.rowwise() += translation.transpose();
  return out;
}

Rigid3d Sim3d::TransformCameraPose(const Rigid3d& cam_from_a) const {
  // b_from_cam = b_from_a * a_from_cam keeps the rotation and maps the camera centre.
  const Rigid3d a_from_cam = cam_from_a.Inverse();
  const Rigid3d b_from_cam(rotation * a_from_cam.rotation, (*this) * a_from_cam.translation);
  return b_from_cam.Inverse();
}

std::ostream& operator<<(std::ostream& stream, const Sim3d& transform) {
  const Eigen::Vector4d q = QuaternionToWxyz(transform.rotation);
  return stream << "Sim3d(scale=" << transform.scale << ", quat_wxyz=[" << q[0] << ", " << q[1]
                << ", " << q[2] << ", " << q[3] << "], t=[" << transform.translation[0] << ", "
                << transform.translation[1] << ", " << transform.translation[2] << "])";
}

}  // namespace g3ar
