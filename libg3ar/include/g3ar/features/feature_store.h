// Features on disk, keyed by image and matcher settings: ROOT/<matcher key>/<image name>.g3f.
// A stored file is reused while the image's size and modification time are unchanged, so no
// image is extracted twice and a rerun reuses everything; a damaged file is re-extracted. A
// matcher that turns images (Matcher::TurnsImages) gets each turned by its heading (the yaw in
// its metadata; images without one unturned), and a changed heading re-extracts the image.
#pragma once

#include <atomic>
#include <filesystem>
#include <string>

#include "g3ar/core/image_collection.h"
#include "g3ar/features/matcher.h"

namespace g3ar {

class FeatureStore {
 public:
  FeatureStore(std::filesystem::path root, const Matcher& matcher);

  // Features of an image of the collection: from disk when valid, else extracted and stored.
  ImageFeatures Get(const ImageCollection& images, image_t image_id) const;
  // Extracts every image not yet stored, on num_threads threads, with progress.
  void ExtractAll(const ImageCollection& images, int num_threads = -1) const;
  // Stores features made elsewhere (another extractor, another tool's keypoints) for an image
  // of the collection, stamped with the image as it is now, so Get returns them instead of
  // extracting; they are matched with this store's matcher, so the descriptors must be what it
  // compares (unit rows; SiftMatcher: 128 RootSIFT values). Throws std::invalid_argument, and
  // stores nothing, when the image size is not positive, the rows of keypoints, scales and
  // descriptors differ, a keypoint or scale is not finite, or a descriptor is not of unit norm.
  void Put(const ImageCollection& images, image_t image_id, const ImageFeatures& features) const;

  std::filesystem::path PathFor(const std::string& image_name) const;
  const Matcher& matcher() const { return matcher_; }  // the matcher that extracts them
  size_t extractions() const { return extractions_.load(); }  // extractions by this store

  static void Save(const std::filesystem::path& path, const ImageFeatures& features,
                   uint64_t image_size, int64_t image_mtime);
  // Throws std::invalid_argument on a damaged file.
  static ImageFeatures Load(const std::filesystem::path& path, uint64_t* image_size,
                            int64_t* image_mtime);

 private:
  std::filesystem::path root_;
  const Matcher& matcher_;
  mutable std::atomic<size_t> extractions_{0};
};

}  // namespace g3ar
