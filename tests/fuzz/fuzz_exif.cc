// A photo's EXIF and XMP (GPS, time, focal length, DJI and senseFly attitude), read by libg3ar's
// own reader (core/exif_reader.h): JPEG, TIFF or PNG, told apart by signature, not by the name.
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
