// Built with -mavx2 and called only when the CPU has AVX2 but not AVX-512BW (see
// nearest_neighbours.h): the quantized search of nearest_neighbours_avx512_kernel.inc on 256-bit
// vectors. It reads the same packing (blocks of 16 second descriptors, 64 bytes per group of four
// values): the lower 32 bytes of a group hold descriptors 0-7 of the block, the upper 32 bytes
// descriptors 8-15, so each block is two halves of 8 lanes. Raw arrays and intrinsics only (see
// nearest_neighbours_vnni.h).
#include <immintrin.h>

#include <cstdint>

#include "nearest_neighbours_vnni.h"

namespace g3ar::internal {
namespace {

// Rows i0 .. i0 + R - 1 of the first image against every block of 16 second descriptors.
template <int R>
void Rows(const uint8_t* packed_second, const float* unit_second, int n2, const uint8_t* first,
          const float* unit_first, int i0, int groups, int32_t* best_j, float* best_out, float* second_out,
          int32_t* best_i, float* col_best) {
  const int blocks = (n2 + 15) / 16;
  const int stride = 4 * groups;
  // VPMADDUBSW sums byte products in pairs into 16 bits, saturating: both sides are 0..127
  // (2 x 127 x 127 < 32768), so nothing saturates; VPMADDWD by ones sums the pairs into 32 bits.
  const __m256i ones = _mm256_set1_epi16(1);
  const __m256i lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  const __m256 none = _mm256_set1_ps(kNoCandidate);
  __m256 best[R][2], second[R][2];
  __m256i index[R][2];
  for (int r = 0; r < R; ++r) {
    for (int h = 0; h < 2; ++h) {
      best[r][h] = none;
      second[r][h] = none;
      index[r][h] = _mm256_set1_epi32(-1);
    }
  }
  for (int jb = 0; jb < blocks; ++jb) {
    __m256i acc[R][2];
    for (int r = 0; r < R; ++r) acc[r][0] = acc[r][1] = _mm256_setzero_si256();
    const uint8_t* a = packed_second + static_cast<size_t>(jb) * groups * 64;
    for (int g = 0; g < groups; ++g) {
      const __m256i low = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(a + 64 * g));
      const __m256i high = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(a + 64 * g + 32));
      for (int r = 0; r < R; ++r) {
        int32_t word;
        __builtin_memcpy(&word, first + static_cast<size_t>(i0 + r) * stride + 4 * g, 4);
        const __m256i b = _mm256_set1_epi32(word);
        acc[r][0] = _mm256_add_epi32(acc[r][0], _mm256_madd_epi16(_mm256_maddubs_epi16(low, b), ones));
        acc[r][1] = _mm256_add_epi32(acc[r][1], _mm256_madd_epi16(_mm256_maddubs_epi16(high, b), ones));
      }
    }
    for (int h = 0; h < 2; ++h) {
      const int base = 16 * jb + 8 * h;
      // Lanes past the last descriptor (the padding of the last block) take no part.
      const __m256 valid = _mm256_castsi256_ps(_mm256_cmpgt_epi32(_mm256_set1_epi32(n2 - base), lanes));
      const __m256i j = _mm256_add_epi32(lanes, _mm256_set1_epi32(base));
      __m256 column = _mm256_loadu_ps(col_best + base);
      __m256i column_index = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(best_i + base));
      const __m256 unit_j = _mm256_loadu_ps(unit_second + base);
      for (int r = 0; r < R; ++r) {
        // Back to the similarity of the unquantized descriptors: one unit per row and column.
        const __m256 value =
            _mm256_mul_ps(_mm256_cvtepi32_ps(acc[r][h]), _mm256_mul_ps(unit_j, _mm256_set1_ps(unit_first[i0 + r])));
        const __m256 v = _mm256_blendv_ps(none, value, valid);
        const __m256 better = _mm256_cmp_ps(v, best[r][h], _CMP_GT_OQ);
        second[r][h] = _mm256_max_ps(second[r][h], _mm256_min_ps(v, best[r][h]));
        best[r][h] = _mm256_max_ps(best[r][h], v);
        index[r][h] = _mm256_blendv_epi8(index[r][h], j, _mm256_castps_si256(better));
        const __m256 column_better = _mm256_cmp_ps(v, column, _CMP_GT_OQ);
        column = _mm256_blendv_ps(column, v, column_better);
        column_index =
            _mm256_blendv_epi8(column_index, _mm256_set1_epi32(i0 + r), _mm256_castps_si256(column_better));
      }
      _mm256_storeu_ps(col_best + base, column);
      _mm256_storeu_si256(reinterpret_cast<__m256i*>(best_i + base), column_index);
    }
  }
  // Across the 16 lanes: the best lane's best, and the larger of its second and the other lanes' best.
  for (int r = 0; r < R; ++r) {
    alignas(32) float b[16], s[16];
    alignas(32) int32_t idx[16];
    for (int h = 0; h < 2; ++h) {
      _mm256_store_ps(b + 8 * h, best[r][h]);
      _mm256_store_ps(s + 8 * h, second[r][h]);
      _mm256_store_si256(reinterpret_cast<__m256i*>(idx + 8 * h), index[r][h]);
    }
    int top = 0;
    for (int l = 1; l < 16; ++l) {
      if (b[l] > b[top] || (b[l] == b[top] && idx[l] >= 0 && (idx[top] < 0 || idx[l] < idx[top]))) top = l;
    }
    float runner_up = s[top];
    for (int l = 0; l < 16; ++l) {
      if (l != top && b[l] > runner_up) runner_up = b[l];
    }
    best_j[i0 + r] = b[top] == kNoCandidate ? -1 : idx[top];
    best_out[i0 + r] = b[top];
    second_out[i0 + r] = runner_up;
  }
}

}  // namespace

void NearestTwoAvx2(const uint8_t* packed_second, const float* unit_second, int n2, const uint8_t* first,
                    const float* unit_first, int n1, int groups, int32_t* best_j, float* best, float* second,
                    int32_t* best_i, float* col_best) {
  const int padded = 16 * ((n2 + 15) / 16);
  for (int j = 0; j < padded; ++j) {
    col_best[j] = kNoCandidate;
    best_i[j] = -1;
  }
  int i = 0;
  for (; i + 3 <= n1; i += 3) {
    Rows<3>(packed_second, unit_second, n2, first, unit_first, i, groups, best_j, best, second, best_i, col_best);
  }
  for (; i < n1; ++i) {
    Rows<1>(packed_second, unit_second, n2, first, unit_first, i, groups, best_j, best, second, best_i, col_best);
  }
}

}  // namespace g3ar::internal
