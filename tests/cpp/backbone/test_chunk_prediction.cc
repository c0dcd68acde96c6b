#include <cstring>
#include <fstream>
#include <random>
#include <set>

#include <catch2/catch.hpp>

#include "g3ar/backbone/backbone.h"
#include "g3ar/backbone/chunk_prediction.h"
#include "g3ar/core/binary_io.h"
#include "test_utils.h"

using namespace g3ar;
using Catch::Matchers::Contains;
namespace fs = std::filesystem;

namespace {

ChunkPrediction MakePrediction() {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<float> uniform(0.1f, 1.0f);
  ChunkPrediction prediction;
  prediction.chunk_id = 12;
  prediction.backbone = "test-backbone";
  prediction.height = 6;
  prediction.width = 8;
  prediction.scale_kind = ScaleKind::kMetric;
  prediction.confidence_kind = ConfidenceKind::kExpPlusOne;
  prediction.pixel_convention = PixelConvention::kHalfCenters;
  for (image_t id : {3u, 9u}) {
    ImagePrediction image;
    image.image_id = id;
    image.registered = id == 3;
    image.cam_from_chunk = Rigid3d(testing::RandomRotation(rng), Eigen::Vector3d(id, -1.0, 0.5));
    image.K << 10, 0, 4, 0, 11, 3, 0, 0, 1;
    image.to_original = {4.0, 4.5, 1.5, -2.0, 32, 27};
    image.depth.resize(6, 8);
    image.confidence.resize(6, 8);
    image.confidence_normalized.resize(6, 8);
    image.valid.resize(6, 8);
    for (Eigen::Index k = 0; k < 48; ++k) {
      image.depth.data()[k] = 1.0f + uniform(rng);
      image.confidence.data()[k] = 1.0f + 10 * uniform(rng);
      image.confidence_normalized.data()[k] = uniform(rng);
      image.valid.data()[k] = k % 5 != 0;
    }
    if (id == 3) {
      image.points = PointRaster::Random(48, 3);
      image.colors = ColorRaster::Constant(48, 3, 77);
    }
    image.keypoints.push_back({7u, 0.5f, 1.25, 2.5, 3.75});
    prediction.images.push_back(image);
  }
  return prediction;
}

void RequireEqual(const ChunkPrediction& a, const ChunkPrediction& b) {
  REQUIRE(a.chunk_id == b.chunk_id);
  REQUIRE(a.backbone == b.backbone);
  REQUIRE(a.height == b.height);
  REQUIRE(a.width == b.width);
  REQUIRE(a.scale_kind == b.scale_kind);
  REQUIRE(a.confidence_kind == b.confidence_kind);
  REQUIRE(a.pixel_convention == b.pixel_convention);
  REQUIRE(a.images.size() == b.images.size());
  for (size_t i = 0; i < a.images.size(); ++i) {
    const ImagePrediction& x = a.images[i];
    const ImagePrediction& y = b.images[i];
    REQUIRE(x.image_id == y.image_id);
    REQUIRE(x.registered == y.registered);
    REQUIRE(x.cam_from_chunk.rotation.coeffs() == y.cam_from_chunk.rotation.coeffs());
    REQUIRE(x.cam_from_chunk.translation == y.cam_from_chunk.translation);
    REQUIRE(x.K == y.K);
    REQUIRE(x.to_original == y.to_original);
    REQUIRE(x.depth == y.depth);
    REQUIRE(x.confidence == y.confidence);
    REQUIRE(x.confidence_normalized == y.confidence_normalized);
    REQUIRE(x.valid == y.valid);
    REQUIRE(x.points == y.points);
    REQUIRE(x.colors == y.colors);
    REQUIRE(x.keypoints.size() == y.keypoints.size());
    for (size_t k = 0; k < x.keypoints.size(); ++k) {
      REQUIRE(x.keypoints[k].keypoint_id == y.keypoints[k].keypoint_id);
      REQUIRE(x.keypoints[k].confidence == y.keypoints[k].confidence);
      REQUIRE(x.keypoints[k].u == y.keypoints[k].u);
      REQUIRE(x.keypoints[k].v == y.keypoints[k].v);
      REQUIRE(x.keypoints[k].depth == y.keypoints[k].depth);
    }
  }
}

std::string ReadBytes(const fs::path& path) {
  std::ifstream stream(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(stream), {});
}

void WriteBytes(const fs::path& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary) << bytes;
}

}  // namespace

TEST_CASE("prediction files round-trip every field") {
  const fs::path dir = testing::FreshTempDir("prediction");
  const ChunkPrediction prediction = MakePrediction();
  prediction.Save(dir / "chunk.g3p");
  RequireEqual(prediction, ChunkPrediction::Load(dir / "chunk.g3p"));
  REQUIRE_FALSE(fs::exists(dir / "chunk.g3p.tmp"));
}

TEST_CASE("a prediction file gives some images' rasters, or none, without reading the others") {
  const fs::path dir = testing::FreshTempDir("prediction_partial");
  const ChunkPrediction prediction = MakePrediction();
  prediction.Save(dir / "chunk.g3p");
  const ChunkPrediction some = ChunkPrediction::Load(dir / "chunk.g3p", std::set<image_t>{3});
  REQUIRE(some.images.size() == 2);
  ChunkPrediction expected = prediction;
  expected.images.pop_back();
  ChunkPrediction first_only = some;
  first_only.images.pop_back();
  RequireEqual(expected, first_only);
  REQUIRE(some.images[0].unread_samples == 0);
  const ImagePrediction& light = some.images[1];
  REQUIRE(light.image_id == 9);
  REQUIRE_FALSE(light.registered);
  REQUIRE(light.cam_from_chunk.translation == prediction.images[1].cam_from_chunk.translation);
  REQUIRE(light.K == prediction.images[1].K);
  REQUIRE(light.to_original == prediction.images[1].to_original);
  REQUIRE(light.depth.size() == 0);
  REQUIRE(light.keypoints.empty());
  REQUIRE(light.unread_samples == 48);  // dense: H x W
  const ChunkPrediction none = ChunkPrediction::Load(dir / "chunk.g3p", std::set<image_t>());
  REQUIRE(none.images[0].unread_samples == 48);
  REQUIRE(none.images[0].colors.size() == 0);
  // A damaged raster is found where it is read: image 9's rasters end the file.
  std::string bytes = ReadBytes(dir / "chunk.g3p");
  bytes[bytes.size() - 3] ^= 0x40;
  WriteBytes(dir / "damaged.g3p", bytes);
  REQUIRE_THROWS_WITH(ChunkPrediction::Load(dir / "damaged.g3p"), Contains("CRC-32 mismatch in image 9's rasters"));
  REQUIRE_THROWS_WITH(ChunkPrediction::Load(dir / "damaged.g3p", std::set<image_t>{9}), Contains("image 9"));
  RequireEqual(expected, [&] {
    ChunkPrediction loaded = ChunkPrediction::Load(dir / "damaged.g3p", std::set<image_t>{3});
    loaded.images.pop_back();
    return loaded;
  }());
}

TEST_CASE("version 1 prediction files (one payload) still load, whole or in part") {
  const fs::path dir = testing::FreshTempDir("prediction_v1");
  const ChunkPrediction prediction = MakePrediction();
  // The version 1 layout: chunk fields, then each image's fields followed by its rasters.
  BinaryWriter writer;
  writer.Write<uint32_t>(prediction.chunk_id);
  writer.WriteString(prediction.backbone);
  for (int32_t value : {prediction.height, prediction.width, static_cast<int32_t>(prediction.scale_kind),
                        static_cast<int32_t>(prediction.confidence_kind),
                        static_cast<int32_t>(prediction.pixel_convention)}) {
    writer.Write<int32_t>(value);
  }
  writer.Write<uint64_t>(prediction.images.size());
  const auto matrix = [&](const auto& m) {
    writer.Write<uint64_t>(static_cast<uint64_t>(m.rows()));
    writer.Write<uint64_t>(static_cast<uint64_t>(m.cols()));
    writer.WriteArray(m.data(), static_cast<size_t>(m.size()));
  };
  for (const ImagePrediction& image : prediction.images) {
    writer.Write<uint32_t>(image.image_id);
    writer.Write<uint8_t>(image.registered ? 1 : 0);
    const Eigen::Quaterniond& q = image.cam_from_chunk.rotation;
    const Eigen::Vector4d wxyz(q.w(), q.x(), q.y(), q.z());
    writer.WriteArray(wxyz.data(), 4);
    writer.WriteArray(image.cam_from_chunk.translation.data(), 3);
    writer.WriteArray(image.K.data(), 9);
    const ModelToOriginal& map = image.to_original;
    for (double value : {map.scale_x, map.scale_y, map.offset_x, map.offset_y}) writer.Write<double>(value);
    writer.Write<int32_t>(map.original_width);
    writer.Write<int32_t>(map.original_height);
    matrix(image.depth);
    matrix(image.confidence);
    matrix(image.confidence_normalized);
    matrix(image.valid);
    matrix(image.points);
    matrix(image.colors);
    writer.WriteVector(image.keypoints);
  }
  WriteBinaryFile(dir / "v1.g3p", "G3ARPRED", 1, writer.buffer());
  RequireEqual(prediction, ChunkPrediction::Load(dir / "v1.g3p"));
  const ChunkPrediction part = ChunkPrediction::Load(dir / "v1.g3p", std::set<image_t>{9});
  REQUIRE(part.images[0].depth.size() == 0);
  REQUIRE(part.images[0].unread_samples == 48);
  REQUIRE(part.images[1].depth == prediction.images[1].depth);
  // Version 1 has no sections: bytes after its payload are an error.
  std::string padded = ReadBytes(dir / "v1.g3p") + "xx";
  WriteBytes(dir / "padded.g3p", padded);
  REQUIRE_THROWS_WITH(ChunkPrediction::Load(dir / "padded.g3p"), Contains("padded"));
}

TEST_CASE("truncated, corrupt and foreign prediction files are rejected clearly") {
  const fs::path dir = testing::FreshTempDir("prediction_bad");
  MakePrediction().Save(dir / "chunk.g3p");
  const std::string bytes = ReadBytes(dir / "chunk.g3p");

  WriteBytes(dir / "truncated.g3p", bytes.substr(0, bytes.size() - 100));
  REQUIRE_THROWS_WITH(ChunkPrediction::Load(dir / "truncated.g3p"), Contains("truncated"));
  WriteBytes(dir / "header_only.g3p", bytes.substr(0, 10));
  REQUIRE_THROWS_WITH(ChunkPrediction::Load(dir / "header_only.g3p"), Contains("truncated"));

  std::string flipped = bytes;
  flipped[flipped.size() / 2] ^= 0x5A;
  WriteBytes(dir / "corrupt.g3p", flipped);
  REQUIRE_THROWS_WITH(ChunkPrediction::Load(dir / "corrupt.g3p"), Contains("CRC-32 mismatch"));

  std::string foreign = bytes;
  foreign.replace(0, 8, "NOTAPRED");
  WriteBytes(dir / "foreign.g3p", foreign);
  REQUIRE_THROWS_WITH(ChunkPrediction::Load(dir / "foreign.g3p"), Contains("not a G3ARPRED file"));

  std::string future = bytes;
  future[8] = 99;
  WriteBytes(dir / "future.g3p", future);
  REQUIRE_THROWS_WITH(ChunkPrediction::Load(dir / "future.g3p"), Contains("version 99"));
  REQUIRE_THROWS_WITH(ChunkPrediction::Load(dir / "absent.g3p"), Contains("cannot open"));
}

TEST_CASE("corrupt sizes behind a valid CRC are caught by the parser's bounds checks") {
  const fs::path dir = testing::FreshTempDir("prediction_sizes");
  MakePrediction().Save(dir / "chunk.g3p");
  const std::string bytes = ReadBytes(dir / "chunk.g3p");
  constexpr size_t kHeader = 24;
  // Head: u32 chunk_id, u64 + 13 bytes backbone name, 5 x i32, then u64 num_images.
  const size_t num_images_offset = kHeader + 4 + 8 + 13 + 20;
  uint64_t head_size = 0;
  std::memcpy(&head_size, bytes.data() + 12, sizeof(head_size));
  REQUIRE(head_size < bytes.size() - kHeader);  // the rasters follow the head
  // The head's CRC recomputed (the rasters' own CRCs, in the head, still guard them).
  const auto with_valid_crc = [&](std::string corrupted) {
    const uint32_t crc = Crc32(corrupted.data() + kHeader, head_size);
    std::memcpy(corrupted.data() + 20, &crc, sizeof(crc));
    return corrupted;
  };
  std::string huge_count = bytes;
  const uint64_t count = uint64_t{1} << 40;
  std::memcpy(huge_count.data() + num_images_offset, &count, sizeof(count));
  WriteBytes(dir / "count.g3p", with_valid_crc(huge_count));
  REQUIRE_THROWS_WITH(ChunkPrediction::Load(dir / "count.g3p"),
                      Contains("field 'images' claims 1099511627776 elements"));
  // Every single-byte change of the payload behind a recomputed CRC fails cleanly or still
  // yields a prediction that passes the contract check: never a crash.
  for (size_t offset = kHeader; offset < bytes.size(); offset += 97) {
    std::string changed = bytes;
    changed[offset] = static_cast<char>(changed[offset] ^ 0xA5);
    WriteBytes(dir / "byte.g3p", with_valid_crc(changed));
    try {
      ChunkPrediction::Load(dir / "byte.g3p").Check();
    } catch (const std::invalid_argument&) {
    }
  }
}

TEST_CASE("the prediction contract is checked with the offending field named") {
  ChunkPrediction prediction = MakePrediction();
  prediction.images[0].confidence.resize(5, 8);
  REQUIRE_THROWS_WITH(prediction.Check(), Contains("'confidence' is 5x8"));
  prediction = MakePrediction();
  prediction.images[1].depth(0, 1) = NAN;
  REQUIRE_THROWS_WITH(prediction.Check(), Contains("image 9: depth at pixel 1"));
  prediction = MakePrediction();
  prediction.images[0].confidence_normalized(0, 1) = 1.5f;
  REQUIRE_THROWS_WITH(prediction.Check(), Contains("not in [0,1]"));
  prediction = MakePrediction();
  prediction.images[1].image_id = 3;
  REQUIRE_THROWS_WITH(prediction.Check(), Contains("predicted twice"));
  prediction = MakePrediction();
  prediction.images[0].K(0, 0) = 0;
  REQUIRE_THROWS_WITH(prediction.Save("unused.g3p"), Contains("positive focal"));
}

TEST_CASE("alignment points follow the contract X = chunk_from_cam (z K^-1 [u v 1])") {
  const ChunkPrediction prediction = MakePrediction();
  const ImagePrediction& image = prediction.images[0];
  const Eigen::Vector3d point = image.PointInChunk(6.0, 1.0, 2.0);
  const Eigen::Vector3d in_cam = image.cam_from_chunk * point;
  REQUIRE(in_cam.z() == Approx(2.0));
  REQUIRE(10 * in_cam.x() / in_cam.z() + 4 == Approx(6.0));
  REQUIRE(11 * in_cam.y() / in_cam.z() + 3 == Approx(1.0));
}

TEST_CASE("a backbone's output is checked against its chunk") {
  const ChunkPrediction prediction = MakePrediction();
  Chunk chunk;
  chunk.chunk_id = 12;
  chunk.core_images = {3};
  chunk.members = {3, 9};
  REQUIRE_NOTHROW(CheckPredictionForChunk(prediction, chunk));
  chunk.members = {3, 9, 10};
  REQUIRE_THROWS_WITH(CheckPredictionForChunk(prediction, chunk), Contains("2 images for chunk 12 of 3"));
  chunk.members = {3, 10};
  REQUIRE_THROWS_WITH(CheckPredictionForChunk(prediction, chunk), Contains("left out image 10"));
  chunk.chunk_id = 13;
  REQUIRE_THROWS_WITH(CheckPredictionForChunk(prediction, chunk), Contains("chunk id 12 for chunk 13"));
}
