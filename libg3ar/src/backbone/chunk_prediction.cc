#include "g3ar/backbone/chunk_prediction.h"

#include <algorithm>
#include <cmath>
#include <set>
#include <unordered_set>

#include <fmt/format.h>

#include "g3ar/core/binary_io.h"
#include "g3ar/core/enum_names.h"
#include "g3ar/core/error.h"

namespace g3ar {
namespace {

constexpr char kPredictionMagic[] = "G3ARPRED";
constexpr uint32_t kPredictionVersion = 2;  // 1: read whole (still read)

// Rasters larger than this (pixels) are rejected as corrupt sizes before allocating.
constexpr int64_t kMaxRasterPixels = int64_t{1} << 28;

template <typename Matrix>
void WriteMatrix(BinaryWriter& writer, const Matrix& matrix) {
  writer.Write<uint64_t>(static_cast<uint64_t>(matrix.rows()));
  writer.Write<uint64_t>(static_cast<uint64_t>(matrix.cols()));
  writer.WriteArray(matrix.data(), static_cast<size_t>(matrix.size()));
}

template <typename Matrix>
void ReadMatrix(BinaryReader& reader, Matrix* matrix, const char* field) {
  const uint64_t rows = reader.Read<uint64_t>(field);
  const uint64_t cols = reader.Read<uint64_t>(field);
  const uint64_t max_elements = static_cast<uint64_t>(kMaxRasterPixels) * 3;
  G3AR_CHECK_ARG(rows <= max_elements && cols <= max_elements && rows * cols <= max_elements &&
                     (Matrix::ColsAtCompileTime == Eigen::Dynamic ||
                      cols == static_cast<uint64_t>(Matrix::ColsAtCompileTime)),
                 "{}: field '{}' has an impossible size {}x{} (corrupt file)", reader.source(),
                 field, rows, cols);
  matrix->resize(static_cast<Eigen::Index>(rows), static_cast<Eigen::Index>(cols));
  reader.ReadArrayInto(matrix->data(), static_cast<size_t>(rows * cols), field);
}

template <typename Enum>
Enum ReadEnum(BinaryReader& reader, const char* field, int max_value) {
  const int32_t value = reader.Read<int32_t>(field);
  G3AR_CHECK_ARG(value >= 0 && value <= max_value, "{}: field '{}' has invalid value {}",
                 reader.source(), field, value);
  return static_cast<Enum>(value);
}

template <typename Raster>
void CheckRasterSize(const Raster& raster, const ChunkPrediction& prediction, image_t image_id,
                     const char* field, bool required) {
  if (!required && raster.size() == 0) return;
  G3AR_CHECK_ARG(raster.rows() == prediction.height && raster.cols() == prediction.width,
                 "chunk {} image {}: '{}' is {}x{}, expected the model resolution {}x{}",
                 prediction.chunk_id, image_id, field, raster.rows(), raster.cols(),
                 prediction.height, prediction.width);
}

}  // namespace

float NormalizedConfidence(ConfidenceKind kind, float raw) {
  if (!std::isfinite(raw)) return 0.0f;
  if (kind == ConfidenceKind::kExpPlusOne) return raw > 1.0f ? 1.0f - 1.0f / raw : 0.0f;
  return std::clamp(raw, 0.0f, 1.0f);
}

const char* ScaleKindName(ScaleKind kind) {
  return kind == ScaleKind::kMetric ? "metric" : "relative";
}

ScaleKind ScaleKindFromName(const std::string& name) {
  return EnumFromName(name, std::array{ScaleKind::kRelative, ScaleKind::kMetric}, &ScaleKindName,
                      "scale kind");
}

const char* ConfidenceKindName(ConfidenceKind kind) {
  switch (kind) {
    case ConfidenceKind::kExpPlusOne:
      return "exp_plus_one";
    case ConfidenceKind::kSigmoid:
      return "sigmoid";
    case ConfidenceKind::kClassical:
      return "classical";
    case ConfidenceKind::kOther:
      return "other";
  }
  return "other";
}

ConfidenceKind ConfidenceKindFromName(const std::string& name) {
  return EnumFromName(name,
                      std::array{ConfidenceKind::kExpPlusOne, ConfidenceKind::kSigmoid,
                                 ConfidenceKind::kClassical, ConfidenceKind::kOther},
                      &ConfidenceKindName, "confidence kind");
}

bool ModelToOriginal::operator==(const ModelToOriginal& other) const {
  return scale_x == other.scale_x && scale_y == other.scale_y && offset_x == other.offset_x &&
         offset_y == other.offset_y && original_width == other.original_width &&
         original_height == other.original_height;
}

Eigen::Vector3d ImagePrediction::PointInChunk(double u, double v, double depth_value) const {
  const Eigen::Vector3d ray((u - K(0, 2)) / K(0, 0), (v - K(1, 2)) / K(1, 1), 1.0);
  return cam_from_chunk.Inverse() * (depth_value * ray);
}

void ChunkPrediction::Check() const {
  G3AR_CHECK_ARG(height > 0 && width > 0, "chunk {}: model resolution must be positive, got {}x{}",
                 chunk_id, height, width);
  std::unordered_set<image_t> seen;
  for (const ImagePrediction& image : images) {
    const image_t id = image.image_id;
    G3AR_CHECK_ARG(seen.insert(id).second, "chunk {}: image {} is predicted twice", chunk_id, id);
    G3AR_CHECK_ARG(image.cam_from_chunk.translation.allFinite() &&
                       image.cam_from_chunk.rotation.coeffs().allFinite() &&
                       std::abs(image.cam_from_chunk.rotation.norm() - 1.0) < 1e-6,
                   "chunk {} image {}: cam_from_chunk is not a finite rigid pose", chunk_id, id);
    G3AR_CHECK_ARG(image.K.allFinite() && image.K(0, 0) > 0 && image.K(1, 1) > 0,
                   "chunk {} image {}: K must be finite with positive focal lengths", chunk_id, id);
    const ModelToOriginal& map = image.to_original;
    G3AR_CHECK_ARG(std::isfinite(map.scale_x) && map.scale_x > 0 && std::isfinite(map.scale_y) &&
                       map.scale_y > 0 && std::isfinite(map.offset_x) &&
                       std::isfinite(map.offset_y),
                   "chunk {} image {}: model-to-original mapping must be finite with positive "
                   "scales",
                   chunk_id, id);
    if (image.IsDense()) {
      CheckRasterSize(image.depth, *this, id, "depth", true);
      CheckRasterSize(image.confidence, *this, id, "confidence", true);
      CheckRasterSize(image.confidence_normalized, *this, id, "confidence_normalized", true);
      CheckRasterSize(image.valid, *this, id, "valid", true);
      const int64_t pixels = static_cast<int64_t>(height) * width;
      G3AR_CHECK_ARG(image.points.size() == 0 || image.points.rows() == pixels,
                     "chunk {} image {}: 'points' has {} rows, expected H*W = {}", chunk_id, id,
                     image.points.rows(), pixels);
      G3AR_CHECK_ARG(image.colors.size() == 0 || image.colors.rows() == pixels,
                     "chunk {} image {}: 'colors' has {} rows, expected H*W = {}", chunk_id, id,
                     image.colors.rows(), pixels);
      for (Eigen::Index k = 0; k < image.depth.size(); ++k) {
        if (!image.valid.data()[k]) continue;
        const float z = image.depth.data()[k];
        const float c = image.confidence_normalized.data()[k];
        G3AR_CHECK_ARG(std::isfinite(z) && z > 0,
                       "chunk {} image {}: depth at pixel {} is {} but marked valid", chunk_id,
                       id, k, z);
        G3AR_CHECK_ARG(c >= 0 && c <= 1,
                       "chunk {} image {}: confidence_normalized at pixel {} is {}, not in [0,1]",
                       chunk_id, id, k, c);
      }
    } else {
      G3AR_CHECK_ARG(image.confidence.size() == 0 && image.valid.size() == 0 &&
                         image.points.size() == 0,
                     "chunk {} image {}: rasters given without depth", chunk_id, id);
    }
    for (const KeypointSample& sample : image.keypoints) {
      G3AR_CHECK_ARG(std::isfinite(sample.u) && std::isfinite(sample.v) &&
                         std::isfinite(sample.depth) && sample.depth > 0 &&
                         sample.confidence >= 0 && sample.confidence <= 1,
                     "chunk {} image {}: keypoint {} has non-finite position, depth <= 0 or "
                     "confidence outside [0,1]",
                     chunk_id, id, sample.keypoint_id);
    }
  }
}

const ImagePrediction* ChunkPrediction::FindImage(image_t image_id) const {
  for (const ImagePrediction& image : images) {
    if (image.image_id == image_id) return &image;
  }
  return nullptr;
}

size_t ChunkPrediction::NumRegistered() const {
  size_t count = 0;
  for (const ImagePrediction& image : images) count += image.registered ? 1 : 0;
  return count;
}

namespace {

void WriteImageMeta(BinaryWriter& writer, const ImagePrediction& image) {
  writer.Write<uint32_t>(image.image_id);
  writer.Write<uint8_t>(image.registered ? 1 : 0);
  const Eigen::Vector4d q = QuaternionToWxyz(image.cam_from_chunk.rotation);
  writer.WriteArray(q.data(), 4);
  writer.WriteArray(image.cam_from_chunk.translation.data(), 3);
  writer.WriteArray(image.K.data(), 9);
  const ModelToOriginal& map = image.to_original;
  for (double value : {map.scale_x, map.scale_y, map.offset_x, map.offset_y}) writer.Write<double>(value);
  writer.Write<int32_t>(map.original_width);
  writer.Write<int32_t>(map.original_height);
}

void ReadImageMeta(BinaryReader& reader, ImagePrediction* image) {
  image->image_id = reader.Read<uint32_t>("image_id");
  image->registered = reader.Read<uint8_t>("registered") != 0;
  Eigen::Vector4d q;
  reader.ReadArrayInto(q.data(), 4, "cam_from_chunk.rotation");
  G3AR_CHECK_ARG(q.allFinite() && q.norm() > 0.5, "{}: image {} has a corrupt rotation", reader.source(),
                 image->image_id);
  image->cam_from_chunk.rotation = QuaternionFromWxyz(q);
  reader.ReadArrayInto(image->cam_from_chunk.translation.data(), 3, "cam_from_chunk.translation");
  reader.ReadArrayInto(image->K.data(), 9, "K");
  ModelToOriginal& map = image->to_original;
  map.scale_x = reader.Read<double>("to_original.scale_x");
  map.scale_y = reader.Read<double>("to_original.scale_y");
  map.offset_x = reader.Read<double>("to_original.offset_x");
  map.offset_y = reader.Read<double>("to_original.offset_y");
  map.original_width = reader.Read<int32_t>("to_original.original_width");
  map.original_height = reader.Read<int32_t>("to_original.original_height");
}

void WriteImageRasters(BinaryWriter& writer, const ImagePrediction& image) {
  WriteMatrix(writer, image.depth);
  WriteMatrix(writer, image.confidence);
  WriteMatrix(writer, image.confidence_normalized);
  WriteMatrix(writer, image.valid);
  WriteMatrix(writer, image.points);
  WriteMatrix(writer, image.colors);
  writer.WriteVector(image.keypoints);
}

void ReadImageRasters(BinaryReader& reader, ImagePrediction* image) {
  ReadMatrix(reader, &image->depth, "depth");
  ReadMatrix(reader, &image->confidence, "confidence");
  ReadMatrix(reader, &image->confidence_normalized, "confidence_normalized");
  ReadMatrix(reader, &image->valid, "valid");
  ReadMatrix(reader, &image->points, "points");
  ReadMatrix(reader, &image->colors, "colors");
  image->keypoints = reader.ReadVector<KeypointSample>("keypoints");
}

void WriteChunkFields(BinaryWriter& writer, const ChunkPrediction& prediction) {
  writer.Write<uint32_t>(prediction.chunk_id);
  writer.WriteString(prediction.backbone);
  writer.Write<int32_t>(prediction.height);
  writer.Write<int32_t>(prediction.width);
  writer.Write<int32_t>(static_cast<int32_t>(prediction.scale_kind));
  writer.Write<int32_t>(static_cast<int32_t>(prediction.confidence_kind));
  writer.Write<int32_t>(static_cast<int32_t>(prediction.pixel_convention));
}

void ReadChunkFields(BinaryReader& reader, ChunkPrediction* prediction) {
  prediction->chunk_id = reader.Read<uint32_t>("chunk_id");
  prediction->backbone = reader.ReadString("backbone");
  prediction->height = reader.Read<int32_t>("height");
  prediction->width = reader.Read<int32_t>("width");
  prediction->scale_kind = ReadEnum<ScaleKind>(reader, "scale_kind", 1);
  prediction->confidence_kind = ReadEnum<ConfidenceKind>(reader, "confidence_kind", 3);
  prediction->pixel_convention = ReadEnum<PixelConvention>(reader, "pixel_convention", 1);
}

ChunkPrediction CheckedAfterLoad(ChunkPrediction prediction, const std::filesystem::path& path) {
  try {
    prediction.Check();
  } catch (const std::invalid_argument& error) {
    G3AR_THROW_ARG("{}: file parses but violates the prediction contract: {}", path.string(), error.what());
  }
  return prediction;
}

// Version 1: one payload (chunk fields, then each image's fields and rasters), read whole.
ChunkPrediction LoadVersion1(const std::string& payload, const std::filesystem::path& path,
                             const std::set<image_t>* rasters_of) {
  BinaryReader reader(payload, path.string());
  ChunkPrediction prediction;
  ReadChunkFields(reader, &prediction);
  // Each image takes at least its fixed-size fields (~250 bytes).
  const uint64_t num_images = reader.ReadCount("images", 200);
  prediction.images.resize(num_images);
  for (ImagePrediction& image : prediction.images) {
    ReadImageMeta(reader, &image);
    ReadImageRasters(reader, &image);
  }
  reader.ExpectEnd();
  prediction = CheckedAfterLoad(std::move(prediction), path);
  if (rasters_of != nullptr) {
    for (ImagePrediction& image : prediction.images) {
      if (rasters_of->count(image.image_id)) continue;
      image.unread_samples = image.IsDense() ? static_cast<size_t>(prediction.height) * prediction.width
                                             : image.keypoints.size();
      image.depth = FloatRaster();
      image.confidence = FloatRaster();
      image.confidence_normalized = FloatRaster();
      image.valid = MaskRaster();
      image.points = PointRaster();
      image.colors = ColorRaster();
      image.keypoints = {};
    }
  }
  return prediction;
}

ChunkPrediction LoadPrediction(const std::filesystem::path& path, const std::set<image_t>* rasters_of) {
  SectionedFileReader file(path, kPredictionMagic, kPredictionVersion);
  if (file.version() == 1) {
    G3AR_CHECK_ARG(file.section_bytes() == 0, "{}: truncated or padded file: {} bytes after the payload",
                   path.string(), file.section_bytes());
    return LoadVersion1(file.head(), path, rasters_of);
  }
  BinaryReader reader(file.head(), path.string());
  ChunkPrediction prediction;
  ReadChunkFields(reader, &prediction);
  // Each image's head fields take ~230 bytes.
  const uint64_t num_images = reader.ReadCount("images", 200);
  prediction.images.resize(num_images);
  struct Section {
    uint64_t offset, size;
    uint32_t crc;
  };
  std::vector<Section> sections(num_images);
  uint64_t end = 0;
  for (uint64_t k = 0; k < num_images; ++k) {
    ImagePrediction& image = prediction.images[k];
    ReadImageMeta(reader, &image);
    const uint64_t samples = reader.Read<uint64_t>("samples");
    sections[k] = {reader.Read<uint64_t>("rasters offset"), reader.Read<uint64_t>("rasters size"),
                   reader.Read<uint32_t>("rasters crc")};
    G3AR_CHECK_ARG(sections[k].offset == end && sections[k].size <= file.section_bytes() - std::min(end, file.section_bytes()),
                   "{}: truncated or corrupt file: image {}'s rasters claim bytes {}..{} after the index, the "
                   "file holds {}",
                   path.string(), image.image_id, sections[k].offset, sections[k].offset + sections[k].size,
                   file.section_bytes());
    end += sections[k].size;
    if (rasters_of != nullptr && !rasters_of->count(image.image_id)) image.unread_samples = samples;
  }
  reader.ExpectEnd();
  G3AR_CHECK_ARG(end == file.section_bytes(), "{}: truncated or padded file: the index announces {} bytes of "
                 "rasters, the file holds {}", path.string(), end, file.section_bytes());
  for (uint64_t k = 0; k < num_images; ++k) {
    ImagePrediction& image = prediction.images[k];
    if (rasters_of != nullptr && !rasters_of->count(image.image_id)) continue;
    const std::string bytes =
        file.ReadSection(sections[k].offset, sections[k].size, sections[k].crc, fmt::format("image {}'s rasters", image.image_id));
    BinaryReader rasters(bytes, path.string());
    ReadImageRasters(rasters, &image);
    rasters.ExpectEnd();
  }
  return CheckedAfterLoad(std::move(prediction), path);
}

}  // namespace

// Version 2: the head holds the chunk fields and each image's fields, with where its rasters lie
// after the head (offset, size, CRC-32) and how many point samples they hold; a reader takes the
// poses alone, or some images' rasters, without reading the rest.
void ChunkPrediction::Save(const std::filesystem::path& path) const {
  Check();
  BinaryWriter head;
  WriteChunkFields(head, *this);
  head.Write<uint64_t>(images.size());
  std::string sections;
  for (const ImagePrediction& image : images) {
    WriteImageMeta(head, image);
    BinaryWriter rasters;
    WriteImageRasters(rasters, image);
    head.Write<uint64_t>(image.IsDense() ? static_cast<uint64_t>(height) * width : image.keypoints.size());
    head.Write<uint64_t>(sections.size());
    head.Write<uint64_t>(rasters.buffer().size());
    head.Write<uint32_t>(Crc32(rasters.buffer().data(), rasters.buffer().size()));
    sections += rasters.buffer();
  }
  WriteSectionedBinaryFile(path, kPredictionMagic, kPredictionVersion, head.buffer(), sections);
}

ChunkPrediction ChunkPrediction::Load(const std::filesystem::path& path) { return LoadPrediction(path, nullptr); }

ChunkPrediction ChunkPrediction::Load(const std::filesystem::path& path, const std::set<image_t>& rasters_of) {
  return LoadPrediction(path, &rasters_of);
}

}  // namespace g3ar
