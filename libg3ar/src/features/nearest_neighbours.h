// The nearest-neighbour search behind descriptor matching: for every first-image descriptor its
// two most similar second-image descriptors, and for every second-image descriptor its most
// similar first-image one (for the mutual test). Two implementations, chosen at run time:
// - portable: the similarity matrix from one float matrix product (AVX2 + FMA when present),
//   then one scan;
// - quantized (CPUs with AVX-512 or AVX2, non-negative descriptors such as (Root)SIFT):
//   descriptors scaled to 7-bit integers (8 for the second image with VNNI), exact integer dot
//   products with VPDPBUSD (VNNI) or VPMADDUBSW + VPMADDWD (AVX-512BW, AVX2), and the scan fused
//   into the product, so the n1 x n2 matrix is never stored. Xeon without VNNI, 4,096 x 4,096
//   RootSIFT-like descriptors: 102 ms per pair with AVX-512BW, 302 ms with the float product
//   (g3ar_bench_matching, one run); AVX2 figures in docs/graph.md.
// Guided matching (only pairs that satisfy an epipolar constraint) has its own search: second
// keypoints bucketed on a grid, and for each first keypoint only the buckets along its epipolar
// band are compared, so it costs a small fraction of the full search.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "descriptor_products.h"
#include "nearest_neighbours_vnni.h"

namespace g3ar::internal {

using KeypointMatrix = Eigen::Matrix<float, Eigen::Dynamic, 2, Eigen::RowMajor>;

// Pairs (i, j) take part only when the Sampson distance of (x1_i, x2_j) to F, with
// x2^T F x1 = 0, is at most max_error pixels and, with predicted positions, x2_j lies within
// max_prediction_error pixels of predicted_i (NaN: i has no partner).
struct EpipolarGuide {
  Eigen::Matrix3d F;
  double max_error = 2.0;
  const KeypointMatrix* keypoints1 = nullptr;
  const KeypointMatrix* keypoints2 = nullptr;
  const KeypointMatrix* predicted = nullptr;
  double max_prediction_error = 0;
};

struct NearestTwo {
  std::vector<int32_t> best_j;  // per first descriptor; -1 when no candidate
  std::vector<float> best, second;  // similarities a.b; -2 when there is none
  std::vector<int32_t> best_i;  // per second descriptor; -1 when no candidate
};

// kQuantized: the VNNI kernel where the CPU has it, else the AVX-512BW one, else the AVX2 one;
// kQuantizedBw, kQuantizedAvx2: that kernel even where a faster one exists (tests, benchmarks).
enum class NearestTwoImpl { kAuto, kPortable, kQuantized, kQuantizedBw, kQuantizedAvx2 };

// Throws std::invalid_argument when a quantized search is asked for and the CPU lacks its
// instructions or the descriptors are negative or not finite; kAuto falls back to the portable
// search then.
NearestTwo FindNearestTwo(const DescriptorMatrix& first, const DescriptorMatrix& second,
                          NearestTwoImpl impl = NearestTwoImpl::kAuto);

// The same over the pairs within the guide's epipolar constraint only (float similarities).
// `exhaustive` compares every pair instead of the bucketed band (the reference for tests).
NearestTwo FindNearestTwoGuided(const DescriptorMatrix& first, const DescriptorMatrix& second,
                                const EpipolarGuide& guide, bool exhaustive = false);

bool CpuHasVnni();
bool CpuHasAvx512Bw();
bool CpuHasAvx2();

}  // namespace g3ar::internal
