// A photo's EXIF and XMP (GPS, time, focal length, DJI and senseFly attitude), read through exiv2.
#include "fuzz_common.h"
#include "g3ar/core/image_metadata.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace g3ar;
  const auto path = fuzz::WriteScratch("photo.jpg", data, size);
  fuzz::ExpectCleanOutcome([&] {
    ImageInfo image;
    FillFromMetadata(ReadImageMetadata(path), &image);
  });
  return 0;
}
