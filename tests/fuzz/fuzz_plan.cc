// The chunk plan (chunks/plan.g3c).
#include "fuzz_common.h"
#include "g3ar/chunking/chunker.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace g3ar;
  const auto path = fuzz::WriteContainer("plan.g3c", "G3ARPLAN", data, size);
  fuzz::ExpectCleanOutcome([&] { ChunkPlan::Load(path); });
  return 0;
}
