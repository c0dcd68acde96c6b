#include "nearest_neighbours.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <optional>

#include "g3ar/core/error.h"

namespace g3ar::internal {
namespace {

// Running "two best" for first descriptors and "best" for second descriptors.
struct Scan {
  explicit Scan(Eigen::Index n1, Eigen::Index n2) {
    out.best_j.assign(n1, -1);
    out.best.assign(n1, kNoCandidate);
    out.second.assign(n1, kNoCandidate);
    out.best_i.assign(n2, -1);
    best_for_second.assign(n2, kNoCandidate);
  }
  // On ties the smaller index wins, whatever the order of the offers.
  void Offer(Eigen::Index i, Eigen::Index j, float s) {
    const int32_t j32 = static_cast<int32_t>(j), i32 = static_cast<int32_t>(i);
    if (s > out.best[i] || (s == out.best[i] && j32 < out.best_j[i])) {
      out.second[i] = out.best[i];
      out.best[i] = s;
      out.best_j[i] = j32;
    } else if (s > out.second[i]) {
      out.second[i] = s;
    }
    if (s > best_for_second[j] || (s == best_for_second[j] && i32 < out.best_i[j])) {
      best_for_second[j] = s;
      out.best_i[j] = i32;
    }
  }
  NearestTwo out;
  std::vector<float> best_for_second;
};

NearestTwo Portable(const DescriptorMatrix& first, const DescriptorMatrix& second) {
  // Column i of `similarity` holds a.b for first-image descriptor i against every second-image
  // descriptor: contiguous, so one pass finds each i's two best and each j's best.
  const Eigen::MatrixXf similarity = DescriptorSimilarity(second, first);  // n2 x n1
  const Eigen::Index n2 = similarity.rows(), n1 = similarity.cols();
  Scan scan(n1, n2);
  for (Eigen::Index i = 0; i < n1; ++i) {
    const float* column = similarity.col(i).data();
    for (Eigen::Index j = 0; j < n2; ++j) {
      if (column[j] < scan.out.second[i] && column[j] < scan.best_for_second[j]) continue;  // most pairs
      scan.Offer(i, j, column[j]);
    }
  }
  return std::move(scan.out);
}

#if defined(G3AR_HAVE_QUANTIZED_KERNELS)
// Row k as bytes 0..levels in units of max(row) / levels (a zero row stays zero, unit 0); byte c
// goes to out[(c / 4) * stride + c % 4]. Returns a negative unit when the row has a negative or
// non-finite value (then the quantized search does not apply).
// Written so that the compiler vectorises it: matching runs it for every descriptor of both
// images of every pair, which with 1,024 features costs half as much as the product itself.
float QuantizeRow(const DescriptorMatrix& descriptors, Eigen::Index k, float levels, uint8_t* out, int stride) {
  const float* row = descriptors.row(k).data();
  const int dim = static_cast<int>(descriptors.cols());
  // Integer reductions over the bit patterns (these vectorise): without the sign bit, finite
  // non-negative floats order as their patterns and an infinity or NaN lies at or above that of
  // +infinity; with it, a negative value other than -0 lies above that of -0.
  uint32_t top_magnitude = 0, top_raw = 0;
  for (int c = 0; c < dim; ++c) {
    uint32_t bits;
    std::memcpy(&bits, row + c, sizeof(bits));
    top_magnitude = std::max(top_magnitude, bits & 0x7FFFFFFFu);
    top_raw = std::max(top_raw, bits);
  }
  if (top_magnitude >= 0x7F800000u || top_raw > 0x80000000u) return -1.0f;
  float top;
  std::memcpy(&top, &top_magnitude, sizeof(top));
  if (!(top > 0.0f)) return 0.0f;
  const float scale = levels / top;
  constexpr int kChunk = 256;
  uint8_t bytes[kChunk];
  for (int begin = 0; begin < dim; begin += kChunk) {
    const int count = std::min(kChunk, dim - begin);
    for (int c = 0; c < count; ++c) {
      bytes[c] = static_cast<uint8_t>(std::min(levels, row[begin + c] * scale + 0.5f));  // rounded
    }
    // Groups of 4 bytes (begin is a multiple of 4): stride 4 makes them contiguous.
    if (stride == 4) {
      std::memcpy(out + begin, bytes, count);
    } else {
      for (int c = 0; c < count; c += 4) std::memcpy(out + (begin + c) / 4 * stride, bytes + c, std::min(4, count - c));
    }
  }
  return top / levels;
}

enum class Kernel { kVnni, kAvx512Bw, kAvx2 };

// Empty when a descriptor is negative or not finite. kVnni: the VPDPBUSD kernel, whose unsigned
// side (the second image) takes 8 bits; the AVX-512BW and AVX2 ones take 7 bits on both sides.
std::optional<NearestTwo> Quantized(const DescriptorMatrix& first, const DescriptorMatrix& second, Kernel kernel) {
  const bool vnni = kernel == Kernel::kVnni;
  const int n1 = static_cast<int>(first.rows()), n2 = static_cast<int>(second.rows());
  const int groups = (static_cast<int>(first.cols()) + 3) / 4, blocks = (n2 + 15) / 16, padded2 = 16 * blocks;
  std::vector<uint8_t> packed(static_cast<size_t>(blocks) * groups * 64, 0);
  std::vector<float> unit_second(padded2, 0.0f), unit_first(n1, 0.0f);
  for (int j = 0; j < n2; ++j) {
    uint8_t* base = packed.data() + static_cast<size_t>(j / 16) * groups * 64 + (j % 16) * 4;
    unit_second[j] = QuantizeRow(second, j, vnni ? 255.0f : 127.0f, base, 64);
    if (unit_second[j] < 0) return std::nullopt;
  }
  std::vector<uint8_t> rows(static_cast<size_t>(n1) * 4 * groups, 0);
  for (int i = 0; i < n1; ++i) {
    unit_first[i] = QuantizeRow(first, i, 127.0f, rows.data() + static_cast<size_t>(i) * 4 * groups, 4);
    if (unit_first[i] < 0) return std::nullopt;
  }
  std::vector<float> column_best(padded2);
  NearestTwo out;
  out.best_j.resize(n1);
  out.best.resize(n1);
  out.second.resize(n1);
  out.best_i.resize(padded2);
  const auto search = vnni ? NearestTwoVnni : kernel == Kernel::kAvx512Bw ? NearestTwoAvx512Bw : NearestTwoAvx2;
  search(packed.data(), unit_second.data(), n2, rows.data(), unit_first.data(), n1, groups, out.best_j.data(),
         out.best.data(), out.second.data(), out.best_i.data(), column_best.data());
  out.best_i.resize(n2);
  return out;
}
#endif

}  // namespace

bool CpuHasVnni() {
#if defined(G3AR_HAVE_QUANTIZED_KERNELS)
  static const bool has = __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
                          __builtin_cpu_supports("avx512vnni");
  return has;
#else
  return false;
#endif
}

bool CpuHasAvx512Bw() {
#if defined(G3AR_HAVE_QUANTIZED_KERNELS)
  static const bool has = __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw");
  return has;
#else
  return false;
#endif
}

bool CpuHasAvx2() {
#if defined(G3AR_HAVE_QUANTIZED_KERNELS)
  static const bool has = __builtin_cpu_supports("avx2");
  return has;
#else
  return false;
#endif
}

NearestTwo FindNearestTwo(const DescriptorMatrix& first, const DescriptorMatrix& second, NearestTwoImpl impl) {
  G3AR_CHECK_ARG(first.cols() == second.cols(), "descriptor sizes differ: {} and {}", first.cols(), second.cols());
  if (impl != NearestTwoImpl::kPortable && first.rows() > 0 && second.rows() > 0) {
#if defined(G3AR_HAVE_QUANTIZED_KERNELS)
    // The fastest kernel the CPU has, or the one asked for.
    std::optional<Kernel> kernel;
    if (impl == NearestTwoImpl::kQuantizedAvx2) {
      if (CpuHasAvx2()) kernel = Kernel::kAvx2;
    } else if (impl == NearestTwoImpl::kQuantizedBw) {
      if (CpuHasAvx512Bw()) kernel = Kernel::kAvx512Bw;
    } else if (CpuHasVnni()) {
      kernel = Kernel::kVnni;
    } else if (CpuHasAvx512Bw()) {
      kernel = Kernel::kAvx512Bw;
    } else if (CpuHasAvx2()) {
      kernel = Kernel::kAvx2;
    }
    if (kernel) {
      std::optional<NearestTwo> quantized = Quantized(first, second, *kernel);
      if (quantized) return std::move(*quantized);
    }
#endif
    G3AR_CHECK_ARG(impl == NearestTwoImpl::kAuto,
                   "the quantized nearest-neighbour search needs AVX-512 (VNNI or BW) or AVX2, as asked, and "
                   "non-negative finite descriptors");
  }
  return Portable(first, second);
}

NearestTwo FindNearestTwoGuided(const DescriptorMatrix& first, const DescriptorMatrix& second,
                                const EpipolarGuide& guide, bool exhaustive) {
  G3AR_CHECK_ARG(first.cols() == second.cols(), "descriptor sizes differ: {} and {}", first.cols(), second.cols());
  const Eigen::Index n1 = first.rows(), n2 = second.rows();
  G3AR_CHECK_ARG(guide.keypoints1 != nullptr && guide.keypoints2 != nullptr && guide.keypoints1->rows() == n1 &&
                     guide.keypoints2->rows() == n2,
                 "guided matching needs one keypoint per descriptor");
  G3AR_CHECK_ARG(guide.max_error > 0 && guide.F.allFinite(), "guided matching needs a finite F and max_error > 0");
  G3AR_CHECK_ARG(guide.predicted == nullptr || (guide.predicted->rows() == n1 && guide.max_prediction_error > 0),
                 "guided matching needs one predicted position per keypoint and max_prediction_error > 0");
  const KeypointMatrix& x1 = *guide.keypoints1;
  const KeypointMatrix& x2 = *guide.keypoints2;
  Scan scan(n1, n2);
  if (n1 == 0 || n2 == 0) return std::move(scan.out);
  // Sampson distance of (x1, x2): |x2 . l| / sqrt(l0^2 + l1^2 + m0^2 + m1^2), l = F x1, m = F^T x2.
  std::vector<double> m_squared(n2);
  double m_squared_max = 0;
  for (Eigen::Index j = 0; j < n2; ++j) {
    const Eigen::Vector3d m = guide.F.transpose() * Eigen::Vector3d(x2(j, 0), x2(j, 1), 1.0);
    m_squared[j] = m.head<2>().squaredNorm();
    m_squared_max = std::max(m_squared_max, m_squared[j]);
  }
  const double t2 = guide.max_error * guide.max_error;
  // Buckets of second keypoints on a grid of about one keypoint per cell.
  const float min_x = x2.col(0).minCoeff(), max_x = x2.col(0).maxCoeff();
  const float min_y = x2.col(1).minCoeff(), max_y = x2.col(1).maxCoeff();
  const double extent = std::max<double>({max_x - min_x, max_y - min_y, 1.0});
  const double cell = std::max(1.0, extent / std::max(1.0, std::sqrt(static_cast<double>(n2))));
  const int cols = static_cast<int>((max_x - min_x) / cell) + 1, rows = static_cast<int>((max_y - min_y) / cell) + 1;
  std::vector<std::vector<int32_t>> buckets(static_cast<size_t>(cols) * rows);
  for (Eigen::Index j = 0; j < n2; ++j) {
    const int c = std::min(cols - 1, static_cast<int>((x2(j, 0) - min_x) / cell));
    const int r = std::min(rows - 1, static_cast<int>((x2(j, 1) - min_y) / cell));
    buckets[static_cast<size_t>(r) * cols + c].push_back(static_cast<int32_t>(j));
  }
  for (Eigen::Index i = 0; i < n1; ++i) {
    const Eigen::Vector3d l = guide.F * Eigen::Vector3d(x1(i, 0), x1(i, 1), 1.0);
    const double l_squared = l.head<2>().squaredNorm();
    Eigen::Vector2d predicted = Eigen::Vector2d::Zero();
    if (guide.predicted != nullptr) {
      predicted = guide.predicted->row(i).transpose().cast<double>();
      if (!predicted.allFinite()) continue;  // no prediction: no admissible partner
    }
    const double r2 = guide.max_prediction_error * guide.max_prediction_error;
    const auto offer_if_admissible = [&](int32_t j) {
      const double e = l.x() * x2(j, 0) + l.y() * x2(j, 1) + l.z();
      if (e * e > t2 * (l_squared + m_squared[j])) return;
      if (guide.predicted != nullptr &&
          (Eigen::Vector2d(x2(j, 0), x2(j, 1)) - predicted).squaredNorm() > r2) {
        return;
      }
      scan.Offer(i, j, first.row(i).dot(second.row(j)));
    };
    if (exhaustive || l_squared < 1e-300) {
      for (Eigen::Index j = 0; j < n2; ++j) offer_if_admissible(static_cast<int32_t>(j));
      continue;
    }
    if (guide.predicted != nullptr) {
      // The square of cells around the prediction.
      const auto cell_of = [&](double value, double origin, int count) {
        return std::clamp(static_cast<int>(std::floor((value - origin) / cell)), -1, count);
      };
      const int c0 = std::max(0, cell_of(predicted.x() - guide.max_prediction_error, min_x, cols));
      const int c1 = std::min(cols - 1, cell_of(predicted.x() + guide.max_prediction_error, min_x, cols));
      const int r0 = std::max(0, cell_of(predicted.y() - guide.max_prediction_error, min_y, rows));
      const int r1 = std::min(rows - 1, cell_of(predicted.y() + guide.max_prediction_error, min_y, rows));
      for (int r = r0; r <= r1; ++r) {
        for (int c = c0; c <= c1; ++c) {
          for (int32_t j : buckets[static_cast<size_t>(r) * cols + c]) offer_if_admissible(j);
        }
      }
      continue;
    }
    // Admissible points lie within `half` pixels of the line (Sampson bound at the largest m).
    const double half = guide.max_error * std::sqrt(1.0 + m_squared_max / l_squared);
    const bool steep = std::abs(l.y()) < std::abs(l.x());  // line closer to vertical: walk rows
    const int outer = steep ? rows : cols, inner = steep ? cols : rows;
    for (int k = 0; k < outer; ++k) {
      // Extent of the band over this row (or column) of cells, along the other axis.
      const double lo = (steep ? min_y : min_x) + k * cell, hi = lo + cell;
      const double a = steep ? l.x() : l.y(), b = steep ? l.y() : l.x();  // a * u + b * v + c = 0
      const double u0 = -(b * lo + l.z()) / a, u1 = -(b * hi + l.z()) / a;
      const double widen = half * std::sqrt(l_squared) / std::abs(a);
      const double origin = steep ? min_x : min_y;
      const int first_cell = std::max(0, static_cast<int>(std::floor((std::min(u0, u1) - widen - origin) / cell)));
      const int last_cell = std::min(inner - 1, static_cast<int>(std::floor((std::max(u0, u1) + widen - origin) / cell)));
      for (int m = first_cell; m <= last_cell; ++m) {
        const size_t bucket = steep ? static_cast<size_t>(k) * cols + m : static_cast<size_t>(m) * cols + k;
        for (int32_t j : buckets[bucket]) offer_if_admissible(j);
      }
    }
  }
  return std::move(scan.out);
}

}  // namespace g3ar::internal
