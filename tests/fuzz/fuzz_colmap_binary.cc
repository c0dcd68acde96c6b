// COLMAP binary models: cameras.bin, images.bin and points3D.bin, each after a 4-byte length.
#include "fuzz_common.h"
#include "g3ar/io/colmap_binary.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace g3ar;
  const std::array<const char*, 3> names = {"cameras.bin", "images.bin", "points3D.bin"};
  const auto folder = fuzz::WriteFolder("binary", names, data, size);
  fuzz::ExpectCleanOutcome([&] { ReadColmapBinaryModel(folder); });
  return 0;
}
