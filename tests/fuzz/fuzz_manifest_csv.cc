// A dataset's metadata.csv and a workspace's images/manifest.csv (the CSV reader and what the
// manifest makes of its cells); the photos are not opened (their EXIF is fuzz_exif's).
#include "fuzz_common.h"
#include "g3ar/core/image_collection.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace g3ar;
  const auto path = fuzz::WriteScratch("metadata.csv", data, size);
  ImageCollectionOptions options;
  options.require_files = false;
  options.read_metadata = false;
  fuzz::ExpectCleanOutcome([&] { ImageCollection::FromManifest(path, fuzz::ScratchFolder() / "images", options); });
  return 0;
}
