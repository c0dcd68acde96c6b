// LAS 1.4 point clouds (io/las.h): the header, the variable length records and the points.
#include "fuzz_common.h"
#include "g3ar/io/las.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace g3ar;
  const auto path = fuzz::WriteScratch("points.las", data, size);
  fuzz::ExpectCleanOutcome([&] { ReadLas(path); });
  return 0;
}
