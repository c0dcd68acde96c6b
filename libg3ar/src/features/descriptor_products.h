// second * first^T for descriptor matrices, on the widest SIMD the CPU offers: the product is
// compiled twice (baseline and AVX2 + FMA) and chosen at run time, so binaries stay portable.
#pragma once

#include <Eigen/Core>

namespace g3ar::internal {

using DescriptorMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// n2 x n1 column-major result.
Eigen::MatrixXf DescriptorSimilarity(const DescriptorMatrix& second, const DescriptorMatrix& first);

// The AVX2 build works on raw row-major arrays: its Eigen instantiations use another index type,
// so they cannot be merged with the baseline ones by the linker.
void DescriptorSimilarityAvx2(const float* second, int n2, const float* first, int n1, int dim,
                              float* out);

}  // namespace g3ar::internal
