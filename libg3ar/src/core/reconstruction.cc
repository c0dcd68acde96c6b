#include "g3ar/core/reconstruction.h"

#include <algorithm>
#include <cmath>

#include "g3ar/core/binary_io.h"
#include "g3ar/core/error.h"

namespace g3ar {
namespace {
constexpr const char* kReconstructionMagic = "G3ARRECN";
constexpr uint32_t kReconstructionVersion = 2;  // 2: sparse points

template <typename T>
void WriteMatrix(BinaryWriter* writer, const T& matrix) {
  writer->WriteArray(matrix.data(), static_cast<size_t>(matrix.size()));
}
}  // namespace

const RegisteredImage* Reconstruction::FindImage(image_t image_id) const {
  const auto it = std::lower_bound(
      images.begin(), images.end(), image_id,
      [](const RegisteredImage& image, image_t id) { return image.image_id < id; });
  if (it == images.end() || it->image_id != image_id) return nullptr;
  return &*it;
}

}  // namespace g3ar

namespace g3ar {

void Reconstruction::Check() const {
  const size_t n = NumPoints();
  G3AR_CHECK_ARG(static_cast<size_t>(colors.rows()) == n && static_cast<size_t>(point_confidence.size()) == n &&
                     point_image.size() == n && point_component.size() == n,
                 "reconstruction: {} points but {} colours, {} confidences, {} image ids, {} components", n,
                 colors.rows(), point_confidence.size(), point_image.size(), point_component.size());
  for (size_t k = 0; k < images.size(); ++k) {
    const RegisteredImage& image = images[k];
    G3AR_CHECK_ARG(k == 0 || images[k - 1].image_id < image.image_id,
                   "reconstruction: images are not sorted by id (image {} after {})", image.image_id,
                   images[k - 1].image_id);
    G3AR_CHECK_ARG(image.component < components.size(), "reconstruction: image {} is in component {} of {}",
                   image.image_id, image.component, components.size());
    G3AR_CHECK_ARG(image.cam_from_world.translation.allFinite() && image.cam_from_world.rotation.coeffs().allFinite(),
                   "reconstruction: image {} has a non-finite pose", image.image_id);
  }
  for (size_t k = 0; k < n; ++k) {
    G3AR_CHECK_ARG(point_component[k] < components.size(), "reconstruction: point {} is in component {} of {}", k,
                   point_component[k], components.size());
  }
  for (size_t k = 0; k < sparse_points.size(); ++k) {
    const SparsePoint& point = sparse_points[k];
    G3AR_CHECK_ARG(point.position.allFinite(), "reconstruction: sparse point {} is not finite", k);
    G3AR_CHECK_ARG(point.component < components.size(), "reconstruction: sparse point {} is in component {} of {}", k,
                   point.component, components.size());
    G3AR_CHECK_ARG(point.track.size() >= 2, "reconstruction: sparse point {} has a track of {} images", k,
                   point.track.size());
    for (const PointObservation& observation : point.track) {
      const RegisteredImage* image = FindImage(observation.image_id);
      G3AR_CHECK_ARG(image != nullptr && image->component == point.component,
                     "reconstruction: sparse point {} is observed in image {}, which is not registered in its "
                     "component {}", k, observation.image_id, point.component);
    }
  }
}

void Reconstruction::Save(const std::filesystem::path& path) const {
  Check();
  BinaryWriter writer;
  writer.Write<uint64_t>(images.size());
  for (const RegisteredImage& image : images) {
    writer.Write<uint32_t>(image.image_id);
    const Camera& camera = image.camera;
    writer.Write<uint32_t>(camera.camera_id);
    writer.Write<int32_t>(camera.width);
    writer.Write<int32_t>(camera.height);
    for (double value : {camera.fx, camera.fy, camera.cx, camera.cy, camera.k1, camera.k2}) writer.Write<double>(value);
    writer.Write<uint8_t>(static_cast<uint8_t>(camera.convention));
    const Eigen::Quaterniond& q = image.cam_from_world.rotation;
    for (double value : {q.w(), q.x(), q.y(), q.z()}) writer.Write<double>(value);
    for (int i = 0; i < 3; ++i) writer.Write<double>(image.cam_from_world.translation[i]);
    writer.Write<uint32_t>(image.source_chunk);
    writer.Write<uint32_t>(image.component);
  }
  writer.Write<uint64_t>(components.size());
  for (const ReconstructionComponent& component : components) {
    writer.Write<uint32_t>(component.reference_chunk);
    writer.WriteVector(component.chunks);
    writer.Write<uint64_t>(component.num_images);
  }
  WriteMatrix(&writer, points);
  WriteMatrix(&writer, colors);
  WriteMatrix(&writer, point_confidence);
  writer.WriteVector(point_image);
  writer.WriteVector(point_component);
  writer.Write<uint64_t>(sparse_points.size());
  for (const SparsePoint& point : sparse_points) {
    for (int i = 0; i < 3; ++i) writer.Write<double>(point.position[i]);
    for (uint8_t c : point.color) writer.Write<uint8_t>(c);
    writer.Write<double>(point.error_px);
    writer.Write<uint32_t>(point.component);
    writer.Write<uint64_t>(point.track.size());
    for (const PointObservation& observation : point.track) {
      writer.Write<uint32_t>(observation.image_id);
      writer.Write<uint32_t>(observation.keypoint);
      writer.Write<float>(observation.pixel.x());
      writer.Write<float>(observation.pixel.y());
    }
  }
  WriteBinaryFile(path, kReconstructionMagic, kReconstructionVersion, writer.buffer());
}

Reconstruction Reconstruction::Load(const std::filesystem::path& path) {
  uint32_t version = 0;
  const std::string payload = ReadBinaryFile(path, kReconstructionMagic, kReconstructionVersion, &version);
  BinaryReader reader(payload, path.string());
  Reconstruction reconstruction;
  const uint64_t num_images = reader.ReadCount("images", 4 + 4 + 8 + 6 * 8 + 1 + 7 * 8 + 8);
  reconstruction.images.resize(num_images);
  for (RegisteredImage& image : reconstruction.images) {
    image.image_id = reader.Read<uint32_t>("image_id");
    Camera& camera = image.camera;
    camera.camera_id = reader.Read<uint32_t>("camera_id");
    camera.width = reader.Read<int32_t>("width");
    camera.height = reader.Read<int32_t>("height");
    for (double* value : {&camera.fx, &camera.fy, &camera.cx, &camera.cy, &camera.k1, &camera.k2}) {
      *value = reader.Read<double>("intrinsics");
    }
    const uint8_t convention = reader.Read<uint8_t>("convention");
    G3AR_CHECK_ARG(convention <= 1, "{}: image {} has pixel convention {}", path.string(), image.image_id,
                   convention);
    camera.convention = static_cast<PixelConvention>(convention);
    double q[4], t[3];
    for (double& value : q) value = reader.Read<double>("rotation");
    for (double& value : t) value = reader.Read<double>("translation");
    image.cam_from_world.rotation = Eigen::Quaterniond(q[0], q[1], q[2], q[3]);
    image.cam_from_world.translation = Eigen::Vector3d(t[0], t[1], t[2]);
    image.source_chunk = reader.Read<uint32_t>("source_chunk");
    image.component = reader.Read<uint32_t>("component");
  }
  const uint64_t num_components = reader.ReadCount("components", 4 + 8 + 8);
  reconstruction.components.resize(num_components);
  for (ReconstructionComponent& component : reconstruction.components) {
    component.reference_chunk = reader.Read<uint32_t>("reference_chunk");
    component.chunks = reader.ReadVector<chunk_t>("component chunks");
    component.num_images = reader.Read<uint64_t>("num_images");
  }
  std::vector<float> xyz = reader.ReadVector<float>("points");
  G3AR_CHECK_ARG(xyz.size() % 3 == 0, "{}: {} point coordinates is not a multiple of 3", path.string(), xyz.size());
  const Eigen::Index n = static_cast<Eigen::Index>(xyz.size() / 3);
  reconstruction.points = Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, 3, Eigen::RowMajor>>(xyz.data(), n, 3);
  const std::vector<uint8_t> rgb = reader.ReadVector<uint8_t>("colors");
  G3AR_CHECK_ARG(rgb.size() == xyz.size(), "{}: {} colour values for {} points", path.string(), rgb.size(), n);
  reconstruction.colors =
      Eigen::Map<const Eigen::Matrix<uint8_t, Eigen::Dynamic, 3, Eigen::RowMajor>>(rgb.data(), n, 3);
  const std::vector<float> confidence = reader.ReadVector<float>("point_confidence");
  reconstruction.point_confidence = Eigen::Map<const Eigen::VectorXf>(confidence.data(),
                                                                      static_cast<Eigen::Index>(confidence.size()));
  reconstruction.point_image = reader.ReadVector<image_t>("point_image");
  reconstruction.point_component = reader.ReadVector<uint32_t>("point_component");
  if (version >= 2) {
    const uint64_t num_sparse = reader.ReadCount("sparse points", 3 * 8 + 3 + 8 + 4 + 8);
    reconstruction.sparse_points.resize(num_sparse);
    for (SparsePoint& point : reconstruction.sparse_points) {
      for (int i = 0; i < 3; ++i) point.position[i] = reader.Read<double>("sparse point position");
      for (uint8_t& c : point.color) c = reader.Read<uint8_t>("sparse point colour");
      point.error_px = reader.Read<double>("sparse point error");
      point.component = reader.Read<uint32_t>("sparse point component");
      point.track.resize(reader.ReadCount("track", 4 + 4 + 4 + 4));
      for (PointObservation& observation : point.track) {
        observation.image_id = reader.Read<uint32_t>("track image");
        observation.keypoint = reader.Read<uint32_t>("track keypoint");
        const float x = reader.Read<float>("track pixel");
        observation.pixel = Eigen::Vector2f(x, reader.Read<float>("track pixel"));
      }
    }
  }
  reader.ExpectEnd();
  reconstruction.Check();
  return reconstruction;
}

}  // namespace g3ar
