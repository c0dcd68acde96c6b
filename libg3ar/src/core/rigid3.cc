#include "g3ar/core/rigid3.h"

#include <cmath>

#include <Eigen/SVD>

#include "g3ar/core/error.h"

namespace g3ar {

Eigen::Quaterniond QuaternionFromWxyz(const Eigen::Vector4d& wxyz) {
  G3AR_CHECK_ARG(wxyz.allFinite() && wxyz.norm() > 1e-12,
                 "quaternion (w,x,y,z) = ({}, {}, {}, {}) is not finite or has zero norm",
                 wxyz[0], wxyz[1], wxyz[2], wxyz[3]);
  return Eigen::Quaterniond(wxyz[0], wxyz[1], wxyz[2], wxyz[3]).normalized();
}

Eigen::Quaterniond QuaternionFromXyzw(const Eigen::Vector4d& xyzw) {
  return QuaternionFromWxyz(Eigen::Vector4d(xyzw[3], xyzw[0], xyzw[1], xyzw[2]));
}

Eigen::Vector4d QuaternionToWxyz(const Eigen::Quaterniond& q) {
  return Eigen::Vector4d(q.w(), q.x(), q.y(), q.z());
}

Eigen::Vector4d QuaternionToXyzw(const Eigen::Quaterniond& q) {
  return Eigen::Vector4d(q.x(), q.y(), q.z(), q.w());
}

Eigen::Matrix3d ProjectToRotation(const Eigen::Matrix3d& matrix, double tolerance) {
  G3AR_CHECK_ARG(matrix.allFinite(), "rotation matrix has non-finite entries");
  const double orthogonality_error =
      (matrix.transpose() * matrix - Eigen::Matrix3d::Identity()).norm();
  G3AR_CHECK_ARG(orthogonality_error <= tolerance && matrix.determinant() > 0,
                 "matrix is not a rotation: |R^T R - I| = {:.3g} (tolerance {:.3g}), det = {:.6g}",
                 orthogonality_error, tolerance, matrix.determinant());
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(matrix, Eigen::ComputeFullU | Eigen::ComputeFullV);
  return svd.matrixU() * svd.matrixV().transpose();
}

Matrix3x4d Rigid3d::ToMatrix3x4() const {
  Matrix3x4d m;
  m.leftCols<3>() = rotation.toRotationMatrix();
  m.col(3) = translation;
  return m;
}

Eigen::Matrix4d Rigid3d::ToMatrix() const {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topRows<3>() = ToMatrix3x4();
  return m;
}

namespace {

void CheckAffineShape(const Eigen::MatrixXd& matrix) {
  G3AR_CHECK_ARG((matrix.rows() == 3 || matrix.rows() == 4) && matrix.cols() == 4,
                 "expected a 3x4 or 4x4 matrix, got {}x{}", matrix.rows(), matrix.cols());
  G3AR_CHECK_ARG(matrix.allFinite(), "transform matrix has non-finite entries");
  if (matrix.rows() == 4) {
    const Eigen::RowVector4d last = matrix.row(3);
    G3AR_CHECK_ARG((last - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff() < 1e-9,
                   "last row of a 4x4 transform must be [0 0 0 1], got [{} {} {} {}]", last[0],
                   last[1], last[2], last[3]);
  }
}

}  // namespace

Rigid3d Rigid3d::FromMatrix(const Eigen::MatrixXd& matrix) {
  CheckAffineShape(matrix);
  const Eigen::Matrix3d rotation = ProjectToRotation(matrix.topLeftCorner<3, 3>());
  return Rigid3d(Eigen::Quaterniond(rotation), matrix.topRightCorner<3, 1>());
}

Rigid3d Rigid3d::Inverse() const {
  const Eigen::Quaterniond inverse_rotation = rotation.conjugate();
  return Rigid3d(inverse_rotation, -(inverse_rotation * translation));
}

Eigen::MatrixX3d Rigid3d::TransformPoints(const Eigen::MatrixX3d& points) const {
  Eigen::MatrixX3d out = points * rotation.toRotationMatrix().transpose();
  out.rowwise() += translation.transpose();
  return out;
}

std::ostream& operator<<(std::ostream& stream, const Rigid3d& transform) {
  const Eigen::Vector4d q = QuaternionToWxyz(transform.rotation);
  return stream << "Rigid3d(quat_wxyz=[" << q[0] << ", " << q[1] << ", " << q[2] << ", " << q[3]
                << "], t=[" << transform.translation[0] << ", " << transform.translation[1]
                << ", " << transform.translation[2] << "])";
}

double RotationAngleBetween(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b) {
  return a.normalized().angularDistance(b.normalized());
}

}  // namespace g3ar
