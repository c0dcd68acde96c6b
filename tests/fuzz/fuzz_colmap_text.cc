// COLMAP text models: cameras.txt, images.txt and points3D.txt, each after a 4-byte length.
#include "fuzz_common.h"
#include "g3ar/io/colmap_text.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace g3ar;
  fuzz::Parts parts(data, size);
  const fuzz::Part cameras = parts.Take(), images = parts.Take(), points = parts.Rest();
  fuzz::WriteScratch("text/cameras.txt", cameras.data, cameras.size);
  fuzz::WriteScratch("text/images.txt", images.data, images.size);
  fuzz::WriteScratch("text/points3D.txt", points.data, points.size);
  fuzz::ExpectCleanOutcome([&] { ReadColmapTextModel(fuzz::ScratchFolder() / "text"); });
  return 0;
}
