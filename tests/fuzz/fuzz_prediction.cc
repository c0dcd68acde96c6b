// Chunk predictions (predictions/chunk_NNNNN.g3p): the whole file, and the poses with one
// image's rasters (what the merge reads first).
#include "fuzz_common.h"
#include "g3ar/backbone/chunk_prediction.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace g3ar;
  const auto path = fuzz::WriteContainer("chunk_00000.g3p", "G3ARPRED", data, size, /*head_length_prefix=*/true);
  fuzz::ExpectCleanOutcome([&] { ChunkPrediction::Load(path); });
  fuzz::ExpectCleanOutcome([&] { ChunkPrediction::Load(path, std::set<image_t>{0}); });
  return 0;
}
