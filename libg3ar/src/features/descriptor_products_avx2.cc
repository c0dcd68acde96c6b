// Compiled with -mavx2 -mfma and called only when the CPU has both (see descriptor_products.h).
// A distinct Eigen index type keeps these template instantiations apart from the baseline ones
// (the same names would otherwise be folded into one at link time).
#define EIGEN_DEFAULT_DENSE_INDEX_TYPE int
#include <Eigen/Core>

namespace g3ar::internal {

void DescriptorSimilarityAvx2(const float* second, int n2, const float* first, int n1, int dim,
                              float* out) {
  using RowMajor = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  const Eigen::Map<const RowMajor> a(second, n2, dim), b(first, n1, dim);
  Eigen::Map<Eigen::MatrixXf> result(out, n2, n1);
  result.noalias() = a * b.transpose();
}

}  // namespace g3ar::internal
