// One image's features (features/KEY/NAME.g3f).
#include "fuzz_common.h"
#include "g3ar/features/feature_store.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace g3ar;
  const auto path = fuzz::WriteContainer("image.jpg.g3f", "G3ARFEAT", data, size);
  uint64_t image_size = 0;
  int64_t image_mtime = 0;
  fuzz::ExpectCleanOutcome([&] { FeatureStore::Load(path, &image_size, &image_mtime); });
  return 0;
}
