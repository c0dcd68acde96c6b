// Built with -mavx512f -mavx512bw and called only when the CPU has them but not VNNI (see
// nearest_neighbours.h): the same kernel as nearest_neighbours_avx512.cc with the byte dot
// product in two steps. Raw arrays and intrinsics only (see there).
#include <immintrin.h>

#include <cstdint>

#include "nearest_neighbours_vnni.h"

namespace g3ar::internal {
namespace {
#include "nearest_neighbours_avx512_kernel.inc"
}  // namespace

void NearestTwoAvx512Bw(const uint8_t* packed_second, const float* unit_second, int n2, const uint8_t* first,
                        const float* unit_first, int n1, int groups, int32_t* best_j, float* best,
                        float* second, int32_t* best_i, float* col_best) {
  // VPMADDUBSW sums byte products in pairs into 16 bits, saturating: both sides are quantized to
  // 0..127 here (2 x 127 x 127 < 32768), so nothing saturates; VPMADDWD by ones sums the pairs.
  const __m512i ones = _mm512_set1_epi16(1);
  const auto dot = [ones](__m512i acc, __m512i a, __m512i b) {
    return _mm512_add_epi32(acc, _mm512_madd_epi16(_mm512_maddubs_epi16(a, b), ones));
  };
  NearestTwoAvx512(dot, packed_second, unit_second, n2, first, unit_first, n1, groups, best_j, best, second, best_i,
                   col_best);
}

}  // namespace g3ar::internal
