// COLMAP binary models: cameras.bin, images.bin and points3D.bin, each after a 4-byte length.
#include "fuzz_common.h"
#include "g3ar/io/colmap_binary.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace g3ar;
  fuzz::Parts parts(data, size);
  const fuzz::Part cameras = parts.Take(), images = parts.Take(), points = parts.Rest();
  fuzz::WriteScratch("binary/cameras.bin", cameras.data, cameras.size);
  fuzz::WriteScratch("binary/images.bin", images.data, images.size);
  fuzz::WriteScratch("binary/points3D.bin", points.data, points.size);
  fuzz::ExpectCleanOutcome([&] { ReadColmapBinaryModel(fuzz::ScratchFolder() / "binary"); });
  return 0;
}
