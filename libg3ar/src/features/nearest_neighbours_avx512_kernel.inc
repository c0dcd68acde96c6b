// The AVX-512 kernel of the quantized nearest-neighbour search, shared by the VNNI build
// (nearest_neighbours_avx512.cc) and the AVX-512BW one (nearest_neighbours_avx512bw.cc): each
// includes it inside its own anonymous namespace, so every instantiation has internal linkage
// and is compiled only with its file's instruction set. `dot(acc, a, b)` adds to each 32-bit
// lane of acc the dot product of a's four unsigned bytes with b's four signed ones.
// Raw arrays and intrinsics only (see nearest_neighbours_vnni.h). No include guard and no
// includes: the including file has <immintrin.h>, <cstdint> and nearest_neighbours_vnni.h.

// Rows i0 .. i0 + R - 1 of the first image against every block of 16 second descriptors.
template <int R, typename Dot>
void Rows(Dot dot, const uint8_t* packed_second, const float* unit_second, int n2, const uint8_t* first, const float* unit_first,
          int i0, int groups, int32_t* best_j, float* best_out, float* second_out,
          int32_t* best_i, float* col_best) {
  const int blocks = (n2 + 15) / 16;
  const int stride = 4 * groups;
  const __m512i lanes = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  const __m512 none = _mm512_set1_ps(kNoCandidate);
  __m512 best[R], second[R];
  __m512i index[R];
  for (int r = 0; r < R; ++r) {
    best[r] = none;
    second[r] = none;
    index[r] = _mm512_set1_epi32(-1);
  }
  for (int jb = 0; jb < blocks; ++jb) {
    __m512i acc[R];
    for (int r = 0; r < R; ++r) acc[r] = _mm512_setzero_si512();
    const uint8_t* a = packed_second + static_cast<size_t>(jb) * groups * 64;
    for (int g = 0; g < groups; ++g) {
      const __m512i av = _mm512_loadu_si512(a + 64 * g);
      for (int r = 0; r < R; ++r) {
        int32_t word;
        __builtin_memcpy(&word, first + static_cast<size_t>(i0 + r) * stride + 4 * g, 4);
        acc[r] = dot(acc[r], av, _mm512_set1_epi32(word));
      }
    }
    const int remaining = n2 - 16 * jb;
    const __mmask16 valid = remaining >= 16 ? static_cast<__mmask16>(0xFFFF)
                                            : static_cast<__mmask16>((1u << remaining) - 1u);
    const __m512i j = _mm512_add_epi32(lanes, _mm512_set1_epi32(16 * jb));
    __m512 column = _mm512_loadu_ps(col_best + 16 * jb);
    __m512i column_index = _mm512_loadu_si512(best_i + 16 * jb);
    const __m512 unit_j = _mm512_loadu_ps(unit_second + 16 * jb);
    for (int r = 0; r < R; ++r) {
      // Back to the similarity of the unquantized descriptors: one unit per row and column.
      const __m512 value = _mm512_mul_ps(_mm512_cvtepi32_ps(acc[r]), _mm512_mul_ps(unit_j, _mm512_set1_ps(unit_first[i0 + r])));
      const __m512 v = _mm512_mask_mov_ps(none, valid, value);
      const __mmask16 better = _mm512_cmp_ps_mask(v, best[r], _CMP_GT_OQ);
      second[r] = _mm512_max_ps(second[r], _mm512_min_ps(v, best[r]));
      best[r] = _mm512_max_ps(best[r], v);
      index[r] = _mm512_mask_mov_epi32(index[r], better, j);
      const __mmask16 column_better = _mm512_cmp_ps_mask(v, column, _CMP_GT_OQ);
      column = _mm512_mask_mov_ps(column, column_better, v);
      column_index = _mm512_mask_mov_epi32(column_index, column_better, _mm512_set1_epi32(i0 + r));
    }
    _mm512_storeu_ps(col_best + 16 * jb, column);
    _mm512_storeu_si512(best_i + 16 * jb, column_index);
  }
  // Across lanes: the best lane's best, and the larger of its second and the other lanes' best.
  for (int r = 0; r < R; ++r) {
    alignas(64) float b[16], s[16];
    alignas(64) int32_t idx[16];
    _mm512_store_ps(b, best[r]);
    _mm512_store_ps(s, second[r]);
    _mm512_store_si512(idx, index[r]);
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

// Every first descriptor against every second one (see NearestTwoVnni).
template <typename Dot>
void NearestTwoAvx512(Dot dot, const uint8_t* packed_second, const float* unit_second, int n2, const uint8_t* first,
                      const float* unit_first, int n1, int groups, int32_t* best_j, float* best, float* second,
                      int32_t* best_i, float* col_best) {
  const int padded = 16 * ((n2 + 15) / 16);
  for (int j = 0; j < padded; ++j) {
    col_best[j] = kNoCandidate;
    best_i[j] = -1;
  }
  int i = 0;
  for (; i + 4 <= n1; i += 4) {
    Rows<4>(dot, packed_second, unit_second, n2, first, unit_first, i, groups, best_j, best, second, best_i, col_best);
  }
  for (; i < n1; ++i) {
    Rows<1>(dot, packed_second, unit_second, n2, first, unit_first, i, groups, best_j, best, second, best_i, col_best);
  }
}
