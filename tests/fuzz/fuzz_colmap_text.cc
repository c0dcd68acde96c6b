// COLMAP text models: cameras.txt, images.txt and points3D.txt, each after a 4-byte length.
#include "fuzz_common.h"
#include "g3ar/io/colmap_text.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace g3ar;
  const std::array<const char*, 3> names = {"cameras.txt", "images.txt", "points3D.txt"};
  const auto folder = fuzz::WriteFolder("text", names, data, size);
  fuzz::ExpectCleanOutcome([&] { ReadColmapTextModel(folder); });
  return 0;
}
