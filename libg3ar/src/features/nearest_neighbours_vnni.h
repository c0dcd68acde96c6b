// The kernels of the quantized nearest-neighbour search (see nearest_neighbours.h): AVX-512 VNNI,
// AVX-512BW and AVX2. Plain types only: this header is included by the translation units built
// with those instruction sets.
#pragma once

#include <cstdint>

namespace g3ar::internal {

// Kernel of the quantized search (nearest_neighbours_avx512.cc, built with AVX-512 flags; raw
// arrays only, so that no inline template is compiled twice with different instruction sets).
// Each descriptor is stored as bytes q with value ~= q * unit (its own unit):
// `packed_second` (0..255): descriptor j's byte 4g + b at [(j / 16) * groups + g] * 64 +
// (j % 16) * 4 + b; `first` (0..127): row-major, 4 * groups bytes per descriptor. Similarities
// are dot(q_i, q_j) * unit_first[i] * unit_second[j]. Outputs: best_j, best, second (n1) and best_i,
// col_best (16 * ceil(n2 / 16)); kNoCandidate marks "none".
constexpr float kNoCandidate = -2.0f;
void NearestTwoVnni(const uint8_t* packed_second, const float* unit_second, int n2, const uint8_t* first,
                    const float* unit_first, int n1, int groups, int32_t* best_j, float* best,
                    float* second, int32_t* best_i, float* col_best);
// The same on AVX-512BW without VNNI (nearest_neighbours_avx512bw.cc): `packed_second` must be
// quantized to 0..127 like `first`.
void NearestTwoAvx512Bw(const uint8_t* packed_second, const float* unit_second, int n2, const uint8_t* first,
                        const float* unit_first, int n1, int groups, int32_t* best_j, float* best,
                        float* second, int32_t* best_i, float* col_best);
// The same on AVX2 (nearest_neighbours_avx2.cc), with the same packing and 7-bit quantization as
// the AVX-512BW kernel: for CPUs without AVX-512 (most laptops, AMD before Zen 4).
void NearestTwoAvx2(const uint8_t* packed_second, const float* unit_second, int n2, const uint8_t* first,
                    const float* unit_first, int n1, int groups, int32_t* best_j, float* best, float* second,
                    int32_t* best_i, float* col_best);

}  // namespace g3ar::internal
