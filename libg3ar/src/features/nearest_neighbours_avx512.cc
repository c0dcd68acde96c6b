// Built with -mavx512f -mavx512bw -mavx512vnni and called only when the CPU has them (see
// nearest_neighbours.h). Raw arrays and intrinsics only: no inline function from a shared header
// may be instantiated here, or the linker could pick this build of it for baseline callers.
#include <immintrin.h>

#include <cstdint>

#include "nearest_neighbours_vnni.h"

namespace g3ar::internal {
namespace {
#include "nearest_neighbours_avx512_kernel.inc"
}  // namespace

void NearestTwoVnni(const uint8_t* packed_second, const float* unit_second, int n2, const uint8_t* first,
                    const float* unit_first, int n1, int groups, int32_t* best_j, float* best,
                    float* second, int32_t* best_i, float* col_best) {
  // VPDPBUSD: the four byte products of each lane, summed into it, in one instruction.
  const auto dot = [](__m512i acc, __m512i a, __m512i b) { return _mm512_dpbusd_epi32(acc, a, b); };
  NearestTwoAvx512(dot, packed_second, unit_second, n2, first, unit_first, n1, groups, best_j, best, second, best_i,
                   col_best);
}

}  // namespace g3ar::internal
