#include "g3ar/features/feature_store.h"

#include <cmath>

#include "g3ar/core/binary_io.h"
#include "g3ar/core/error.h"
#include "g3ar/core/logging.h"
#include "g3ar/core/progress.h"
#include "g3ar/core/threading.h"

namespace g3ar {
namespace fs = std::filesystem;

namespace {

constexpr char kFeatureMagic[] = "G3ARFEAT";
// 2: the turn before detection (ImageFeatures::turn_deg); version 1 files read as unturned.
constexpr uint32_t kFeatureVersion = 2;

void ImageStamp(const fs::path& path, uint64_t* size, int64_t* mtime) {
  std::error_code error;
  *size = fs::file_size(path, error);
  if (error) G3AR_THROW_RUNTIME("cannot read image {}: {}", path.string(), error.message());
  *mtime = static_cast<int64_t>(fs::last_write_time(path).time_since_epoch().count());
}

// The turn a matcher that turns images wants for this one: its heading (metadata yaw), 0 without one.
double TurnFor(const Matcher& matcher, const ImageInfo& image) {
  if (!matcher.TurnsImages() || !image.attitude_deg || !std::isfinite((*image.attitude_deg)[2])) return 0;
  return (*image.attitude_deg)[2];
}

}  // namespace

FeatureStore::FeatureStore(fs::path root, const Matcher& matcher)
    : root_(std::move(root)), matcher_(matcher) {}

fs::path FeatureStore::PathFor(const std::string& image_name) const {
  return root_ / matcher_.Key() / (image_name + ".g3f");
}

void FeatureStore::Save(const fs::path& path, const ImageFeatures& features, uint64_t image_size,
                        int64_t image_mtime) {
  BinaryWriter writer;
  writer.Write<uint64_t>(image_size);
  writer.Write<int64_t>(image_mtime);
  writer.Write<int32_t>(features.width);
  writer.Write<int32_t>(features.height);
  writer.Write<uint64_t>(static_cast<uint64_t>(features.descriptors.cols()));
  writer.WriteArray(features.keypoints.data(), static_cast<size_t>(features.keypoints.size()));
  writer.WriteArray(features.scales.data(), static_cast<size_t>(features.scales.size()));
  writer.WriteArray(features.descriptors.data(), static_cast<size_t>(features.descriptors.size()));
  writer.Write<double>(features.turn_deg);
  WriteBinaryFile(path, kFeatureMagic, kFeatureVersion, writer.buffer());
}

ImageFeatures FeatureStore::Load(const fs::path& path, uint64_t* image_size, int64_t* image_mtime) {
  uint32_t version = 0;
  const std::string payload = ReadBinaryFile(path, kFeatureMagic, kFeatureVersion, &version);
  BinaryReader reader(payload, path.string());
  ImageFeatures features;
  *image_size = reader.Read<uint64_t>("image_size");
  *image_mtime = reader.Read<int64_t>("image_mtime");
  features.width = reader.Read<int32_t>("width");
  features.height = reader.Read<int32_t>("height");
  const uint64_t dim = reader.Read<uint64_t>("descriptor_size");
  G3AR_CHECK_ARG(dim > 0 && dim <= 4096, "{}: impossible descriptor size {}", path.string(), dim);
  const std::vector<float> keypoints = reader.ReadVector<float>("keypoints");
  G3AR_CHECK_ARG(keypoints.size() % 2 == 0, "{}: odd keypoint array", path.string());
  const Eigen::Index n = static_cast<Eigen::Index>(keypoints.size() / 2);
  features.keypoints.resize(n, 2);
  std::copy(keypoints.begin(), keypoints.end(), features.keypoints.data());
  features.scales.resize(n);
  reader.ReadArrayInto(features.scales.data(), static_cast<size_t>(n), "scales");
  features.descriptors.resize(n, static_cast<Eigen::Index>(dim));
  reader.ReadArrayInto(features.descriptors.data(), static_cast<size_t>(n * dim), "descriptors");
  if (version >= 2) features.turn_deg = reader.Read<double>("turn_deg");
  G3AR_CHECK_ARG(std::isfinite(features.turn_deg), "{}: turn is not finite", path.string());
  reader.ExpectEnd();
  return features;
}

ImageFeatures FeatureStore::Get(const ImageCollection& images, image_t image_id) const {
  const fs::path image_path = images.ImagePath(image_id);
  uint64_t size = 0;
  int64_t mtime = 0;
  ImageStamp(image_path, &size, &mtime);
  const fs::path path = PathFor(images.Image(image_id).name);
  const double turn = TurnFor(matcher_, images.Image(image_id));
  if (fs::exists(path)) {
    try {
      uint64_t stored_size = 0;
      int64_t stored_mtime = 0;
      ImageFeatures features = Load(path, &stored_size, &stored_mtime);
      // A changed heading (metadata edited) re-extracts as a changed image does.
      if (stored_size == size && stored_mtime == mtime && features.turn_deg == turn) return features;
    } catch (const std::invalid_argument& error) {
      LogWarning("re-extracting {}: stored features unusable ({})", images.Image(image_id).name, error.what());
    }
  }
  ImageFeatures features =
      matcher_.TurnsImages() ? matcher_.ExtractTurned(image_path, turn) : matcher_.Extract(image_path);
  if (features.turn_deg != turn) {
    G3AR_THROW_RUNTIME("matcher '{}' returned features of {} turned by {} degrees, asked for {}", matcher_.Key(),
                       images.Image(image_id).name, features.turn_deg, turn);
  }
  ++extractions_;
  Save(path, features, size, mtime);
  return features;
}

void FeatureStore::Put(const ImageCollection& images, image_t image_id, const ImageFeatures& features) const {
  const std::string& name = images.Image(image_id).name;
  G3AR_CHECK_ARG(features.width > 0 && features.height > 0, "features of {}: image size {} x {} is not positive", name,
                 features.width, features.height);
  const Eigen::Index n = features.keypoints.rows();
  G3AR_CHECK_ARG(features.scales.size() == n && features.descriptors.rows() == n,
                 "features of {}: {} keypoints, {} scales and {} descriptors (one of each per keypoint)", name, n,
                 features.scales.size(), features.descriptors.rows());
  const double turn = TurnFor(matcher_, images.Image(image_id));
  G3AR_CHECK_ARG(features.turn_deg == turn, "features of {}: turned by {} degrees, but matcher '{}' {}", name,
                 features.turn_deg, matcher_.Key(),
                 matcher_.TurnsImages() ? fmt::format("turns this image by {} (its heading)", turn)
                                        : std::string("does not turn images (turn 0)"));
  G3AR_CHECK_ARG(n == 0 || features.descriptors.cols() > 0, "features of {}: descriptors have no columns", name);
  for (Eigen::Index k = 0; k < n; ++k) {
    G3AR_CHECK_ARG(features.keypoints.row(k).allFinite() && std::isfinite(features.scales[k]),
                   "features of {}: keypoint {} is not finite ({}, {}, scale {})", name, k, features.keypoints(k, 0),
                   features.keypoints(k, 1), features.scales[k]);
    const float norm = features.descriptors.row(k).norm();
    G3AR_CHECK_ARG(std::abs(norm - 1.0f) < 1e-3f, "features of {}: descriptor {} has norm {} (unit rows expected)",
                   name, k, norm);
  }
  uint64_t size = 0;
  int64_t mtime = 0;
  ImageStamp(images.ImagePath(image_id), &size, &mtime);
  Save(PathFor(name), features, size, mtime);
}

void FeatureStore::ExtractAll(const ImageCollection& images, int num_threads) const {
  ProgressReporter progress("features", images.NumImages());
  ParallelFor(images.NumImages(), num_threads, [&](size_t k) {
    Get(images, static_cast<image_t>(k));
    progress.Advance();
  });
}

}  // namespace g3ar
