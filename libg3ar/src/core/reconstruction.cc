#include "g3ar/core/reconstruction.h"

#include <algorithm>

namespace g3ar {

const RegisteredImage* Reconstruction::FindImage(image_t image_id) const {
  const auto it = std::lower_bound(
      images.begin(), images.end(), image_id,
      [](const RegisteredImage& image, image_t id) { return image.image_id < id; });
  if (it == images.end() || it->image_id != image_id) return nullptr;
  return &*it;
}

}  // namespace g3ar
