#include "g3ar/io/colmap_binary.h"

#include <cstring>
#include <fstream>
#include <iterator>
#include <limits>
#include <string>

#include "g3ar/core/atomic_file.h"
#include "g3ar/core/error.h"

namespace g3ar {
namespace {

// Little-endian writer (x86-64 and ARM64 are little-endian; checked below) into an atomic file,
// which Commit renames into place.
class Writer {
 public:
  explicit Writer(const std::filesystem::path& path) : file_(path) {}
  template <typename T>
  void Put(T value) {
    file_.stream().write(reinterpret_cast<const char*>(&value), sizeof(T));
  }
  void PutString(const std::string& text) {
    file_.stream().write(text.c_str(), static_cast<std::streamsize>(text.size() + 1));
  }
  void Commit() { file_.Commit(); }

 private:
  AtomicFileWriter file_;
};

class Reader {
 public:
  explicit Reader(const std::filesystem::path& path) : path_(path) {
    std::ifstream in(path, std::ios::binary);
    G3AR_CHECK_ARG(in.good(), "cannot open {}", path.string());
    data_.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  template <typename T>
  T Get(const char* field) {
    G3AR_CHECK_ARG(offset_ + sizeof(T) <= data_.size(), "{}: truncated at '{}' (byte {})", path_.string(), field,
                   offset_);
    T value;
    std::memcpy(&value, data_.data() + offset_, sizeof(T));
    offset_ += sizeof(T);
    return value;
  }
  std::string GetString(const char* field) {
    const size_t end = data_.find('\0', offset_);
    G3AR_CHECK_ARG(end != std::string::npos, "{}: unterminated '{}'", path_.string(), field);
    std::string text = data_.substr(offset_, end - offset_);
    offset_ = end + 1;
    return text;
  }
  void Skip(uint64_t bytes, const char* field) {
    G3AR_CHECK_ARG(bytes <= data_.size() - offset_, "{}: truncated in '{}'", path_.string(), field);
    offset_ += bytes;
  }
  uint64_t Count(const char* field, size_t min_element_size) {
    const uint64_t count = Get<uint64_t>(field);
    G3AR_CHECK_ARG(count <= (data_.size() - offset_) / std::max<size_t>(1, min_element_size),
                   "{}: impossible count {} for '{}'", path_.string(), count, field);
    return count;
  }

 private:
  std::filesystem::path path_;
  std::string data_;
  size_t offset_ = 0;
};

void CheckLittleEndian() {
  const uint16_t probe = 1;
  uint8_t first = 0;
  std::memcpy(&first, &probe, 1);
  G3AR_CHECK_ARG(first == 1, "COLMAP binary files are little-endian; this machine is not");
}

}  // namespace

void WriteColmapBinaryModel(const std::filesystem::path& folder, const std::vector<Camera>& cameras,
                            const std::vector<ColmapImage>& images, const std::vector<ColmapPoint3D>& points) {
  CheckLittleEndian();
  CheckColmapTracks(images, points);
  std::filesystem::create_directories(folder);
  for (const ColmapImage& image : images) {  // before any file is written
    G3AR_CHECK_ARG(image.name.find('\0') == std::string::npos, "image name holds a NUL: '{}'", image.name);
  }
  // All three written before any is renamed into place: a failure leaves the old model whole.
  Writer cameras_file(folder / "cameras.bin"), images_file(folder / "images.bin"),
      points_file(folder / "points3D.bin");
  {
    Writer& out = cameras_file;
    out.Put<uint64_t>(cameras.size());
    for (const Camera& camera : cameras) {
      camera.Check();
      out.Put<uint32_t>(camera.camera_id + 1);
      out.Put<int32_t>(ColmapCameraModel(camera));
      out.Put<uint64_t>(camera.width);
      out.Put<uint64_t>(camera.height);
      for (double p : ColmapCameraParams(camera)) out.Put<double>(p);
    }
  }
  {
    Writer& out = images_file;
    out.Put<uint64_t>(images.size());
    for (const ColmapImage& image : images) {
      out.Put<uint32_t>(image.image_id + 1);
      const Eigen::Vector4d q = QuaternionToWxyz(image.cam_from_world.rotation);
      for (int k = 0; k < 4; ++k) out.Put<double>(q[k]);
      for (int k = 0; k < 3; ++k) out.Put<double>(image.cam_from_world.translation[k]);
      out.Put<uint32_t>(image.camera_id + 1);
      out.PutString(image.name);
      out.Put<uint64_t>(image.points2D.size());
      for (size_t k = 0; k < image.points2D.size(); ++k) {
        out.Put<double>(image.points2D[k].x() + 0.5);
        out.Put<double>(image.points2D[k].y() + 0.5);
        const int64_t id = image.point3D_ids[k];
        out.Put<uint64_t>(id < 0 ? std::numeric_limits<uint64_t>::max() : static_cast<uint64_t>(id) + 1);
      }
    }
  }
  Writer& out = points_file;
  out.Put<uint64_t>(points.size());
  for (const ColmapPoint3D& point : points) {
    out.Put<uint64_t>(point.point3D_id + 1);
    for (int k = 0; k < 3; ++k) out.Put<double>(point.xyz[k]);
    for (uint8_t c : point.color) out.Put<uint8_t>(c);
    out.Put<double>(point.error);
    out.Put<uint64_t>(point.track.size());
    for (const auto& [image_id, index] : point.track) {
      out.Put<uint32_t>(image_id + 1);
      out.Put<uint32_t>(index);
    }
  }
  cameras_file.Commit();
  images_file.Commit();
  points_file.Commit();
}

ColmapModel ReadColmapBinaryModel(const std::filesystem::path& folder) {
  CheckLittleEndian();
  ColmapModel model;
  {
    Reader in(folder / "cameras.bin");
    const uint64_t count = in.Count("cameras", 24);
    for (uint64_t k = 0; k < count; ++k) {
      const uint32_t id = in.Get<uint32_t>("camera_id");
      const int32_t kind = in.Get<int32_t>("model");
      const uint64_t width = in.Get<uint64_t>("width"), height = in.Get<uint64_t>("height");
      const int num_params = ColmapModelNumParams(kind, (folder / "cameras.bin").string());
      std::vector<double> p(num_params);
      for (double& value : p) value = in.Get<double>("params");
      model.cameras.push_back(CameraFromColmap(id, kind, static_cast<int>(width), static_cast<int>(height), p));
    }
  }
  {
    Reader in(folder / "images.bin");
    const uint64_t count = in.Count("images", 64);
    for (uint64_t k = 0; k < count; ++k) {
      ColmapImage image;
      image.image_id = in.Get<uint32_t>("image_id") - 1;
      Eigen::Vector4d q;
      for (int c = 0; c < 4; ++c) q[c] = in.Get<double>("quaternion");
      Eigen::Vector3d t;
      for (int c = 0; c < 3; ++c) t[c] = in.Get<double>("translation");
      image.cam_from_world = Rigid3d(QuaternionFromWxyz(q), t);
      image.camera_id = in.Get<uint32_t>("camera_id") - 1;
      image.name = in.GetString("name");
      const uint64_t points = in.Count("points2D", 24);
      for (uint64_t p = 0; p < points; ++p) {
        const double x = in.Get<double>("point2D x");
        const double y = in.Get<double>("point2D y");
        const uint64_t id = in.Get<uint64_t>("point3D_id");
        // COLMAP numbers points from 1 and writes 2^64 - 1 for none; 0 and ids beyond 2^63 - 1
        // are no point3D id (the latter overflowed the conversion to a signed id).
        const bool none = id == std::numeric_limits<uint64_t>::max();
        G3AR_CHECK_ARG(none || (id >= 1 && id <= static_cast<uint64_t>(std::numeric_limits<int64_t>::max())),
                       "{}: image {}'s point {} observes point3D id {}, which is no COLMAP id",
                       (folder / "images.bin").string(), image.name, p, id);
        image.points2D.emplace_back(x - 0.5, y - 0.5);
        image.point3D_ids.push_back(none ? -1 : static_cast<int64_t>(id) - 1);
      }
      model.images.push_back(std::move(image));
    }
  }
  Reader in(folder / "points3D.bin");
  const uint64_t count = in.Count("points", 8 + 24 + 3 + 8 + 8);
  for (uint64_t k = 0; k < count; ++k) {
    ColmapPoint3D point;
    point.point3D_id = in.Get<uint64_t>("point3D_id") - 1;
    for (int c = 0; c < 3; ++c) point.xyz[c] = in.Get<double>("xyz");
    for (uint8_t& c : point.color) c = in.Get<uint8_t>("rgb");
    point.error = in.Get<double>("error");
    const uint64_t length = in.Count("track", 8);
    for (uint64_t e = 0; e < length; ++e) {
      const uint32_t image_id = in.Get<uint32_t>("track image_id");
      point.track.emplace_back(image_id - 1, in.Get<uint32_t>("track point2D_idx"));
    }
    model.points.push_back(std::move(point));
  }
  model.num_points = model.points.size();
  return model;
}

}  // namespace g3ar
