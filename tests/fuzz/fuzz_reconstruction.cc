// The merged reconstruction (merge/reconstruction.g3r).
#include "fuzz_common.h"
#include "g3ar/core/reconstruction.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace g3ar;
  const auto path = fuzz::WriteContainer("reconstruction.g3r", "G3ARRECN", data, size);
  fuzz::ExpectCleanOutcome([&] { Reconstruction::Load(path); });
  return 0;
}
