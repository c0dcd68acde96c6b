// PLY point clouds (ascii and binary little/big endian).
#include "fuzz_common.h"
#include "g3ar/io/ply.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace g3ar;
  const auto path = fuzz::WriteScratch("points.ply", data, size);
  fuzz::ExpectCleanOutcome([&] { ReadPly(path); });
  return 0;
}
