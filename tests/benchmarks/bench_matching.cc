// Descriptor nearest-neighbour search: milliseconds per image pair for each implementation this
// CPU has (portable float product, quantized AVX2, AVX-512BW and AVX-512 VNNI), on random
// non-negative unit descriptors (RootSIFT-like) with planted matches, and whether they agree.
//   g3ar_bench_matching [--features N] [--dim D] [--pairs P]
#include <chrono>
#include <cstdio>
#include <cstring>
#include <random>
#include <string>

#include "features/nearest_neighbours.h"

using namespace g3ar;
using internal::NearestTwo;
using internal::NearestTwoImpl;

int main(int argc, char** argv) {
  int n = 4096, dim = 128, pairs = 5;
  for (int a = 1; a + 1 < argc; a += 2) {
    const std::string flag = argv[a];
    if (flag == "--features") n = std::stoi(argv[a + 1]);
    else if (flag == "--dim") dim = std::stoi(argv[a + 1]);
    else if (flag == "--pairs") pairs = std::stoi(argv[a + 1]);
    else {
      std::fprintf(stderr, "usage: g3ar_bench_matching [--features N] [--dim D] [--pairs P]\n");
      return 2;
    }
  }
  std::mt19937_64 rng(3);
  std::exponential_distribution<float> value(4.0f);
  std::normal_distribution<float> noise(0, 0.02f);
  internal::DescriptorMatrix first(n, dim), second(n, dim);
  for (int i = 0; i < n; ++i) {
    for (int k = 0; k < dim; ++k) first(i, k) = value(rng);
    first.row(i).normalize();
  }
  // Half the second image's descriptors are noisy copies of the first's (reversed order).
  for (int j = 0; j < n; ++j) {
    for (int k = 0; k < dim; ++k) second(j, k) = j % 2 == 0 ? std::max(0.0f, first(n - 1 - j, k) + noise(rng)) : value(rng);
    second.row(j).normalize();
  }
  struct Impl {
    const char* name;
    NearestTwoImpl impl;
    bool available;
  };
  const Impl impls[] = {{"portable (float product)", NearestTwoImpl::kPortable, true},
                        {"quantized, AVX2", NearestTwoImpl::kQuantizedAvx2, internal::CpuHasAvx2()},
                        {"quantized, AVX-512BW", NearestTwoImpl::kQuantizedBw, internal::CpuHasAvx512Bw()},
                        {"quantized, AVX-512 VNNI", NearestTwoImpl::kQuantized, internal::CpuHasVnni()}};
  std::printf("%d x %d descriptors of %d values, %d pairs per implementation, 1 thread\n", n, n, dim, pairs);
  NearestTwo reference;
  double reference_ms = 0;
  for (const Impl& impl : impls) {
    if (!impl.available) {
      std::printf("  %-26s not on this CPU\n", impl.name);
      continue;
    }
    NearestTwo result = internal::FindNearestTwo(first, second, impl.impl);  // warm-up
    const auto start = std::chrono::steady_clock::now();
    for (int p = 0; p < pairs; ++p) result = internal::FindNearestTwo(first, second, impl.impl);
    const double ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count() / pairs;
    if (impl.impl == NearestTwoImpl::kPortable) {
      reference = result;
      reference_ms = ms;
    }
    int same = 0;
    for (int i = 0; i < n; ++i) same += result.best_j[i] == reference.best_j[i];
    std::printf("  %-26s %8.1f ms per pair (%5.1fx the portable search), best match as the float search's: %.4f\n",
                impl.name, ms, reference_ms / ms, static_cast<double>(same) / n);
  }
  return 0;
}
