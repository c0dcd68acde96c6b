// What a backbone returns for one chunk (docs/backbones.md, "The backbone contract"): per image a pose in
// the chunk's own frame, intrinsics at model resolution, how model pixels map back to the
// original image, and either dense rasters (depth, confidence, valid mask, optional point map and
// colours) or sparse keypoint samples (classical SfM).
// Alignment points are computed from depth the same way for every backbone:
//   X_chunk = chunk_from_cam * (z * K^-1 [u, v, 1]).
#pragma once

#include <cstdint>
#include <filesystem>
#include <set>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "g3ar/core/camera.h"
#include "g3ar/core/rigid3.h"
#include "g3ar/core/types.h"

namespace g3ar {

using FloatRaster = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using MaskRaster = Eigen::Matrix<uint8_t, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using PointRaster = Eigen::Matrix<float, Eigen::Dynamic, 3, Eigen::RowMajor>;    // H*W x 3
using ColorRaster = Eigen::Matrix<uint8_t, Eigen::Dynamic, 3, Eigen::RowMajor>;  // H*W x 3

enum class ScaleKind { kRelative, kMetric };

// What the raw confidence values are.
enum class ConfidenceKind {
  kExpPlusOne,  // 1 + exp(x) >= 1 (VGGT depth_conf, DA3 conf)
  kSigmoid,     // probability in [0, 1] (Pi3 sigmoid of logits)
  kClassical,   // track length / reprojection based score (classical backbone)
  kOther,
};

// A raw confidence of the given kind mapped to [0, 1], monotonically: 1 - 1 / c for
// 1 + exp(x) confidences, the value itself (clamped) for probabilities and other kinds; 0 for
// non-finite values.
float NormalizedConfidence(ConfidenceKind kind, float raw);

const char* ScaleKindName(ScaleKind kind);
ScaleKind ScaleKindFromName(const std::string& name);
const char* ConfidenceKindName(ConfidenceKind kind);
ConfidenceKind ConfidenceKindFromName(const std::string& name);

// Maps model-resolution pixel coordinates to original-image pixel coordinates (same pixel
// convention): x_orig = scale_x * x_model + offset_x, y_orig = scale_y * y_model + offset_y.
// Offsets absorb the crop or pad applied when the image was brought to model resolution.
struct ModelToOriginal {
  double scale_x = 1, scale_y = 1;
  double offset_x = 0, offset_y = 0;
  int original_width = 0, original_height = 0;

  Eigen::Vector2d Apply(const Eigen::Vector2d& model_pixel) const {
    return {scale_x * model_pixel.x() + offset_x, scale_y * model_pixel.y() + offset_y};
  }
  Eigen::Vector2d Invert(const Eigen::Vector2d& original_pixel) const {
    return {(original_pixel.x() - offset_x) / scale_x, (original_pixel.y() - offset_y) / scale_y};
  }
  bool operator==(const ModelToOriginal& other) const;
};

// One depth sample at a keypoint; keypoint_id indexes the image's features, shared across chunks,
// so two chunks' samples with the same (image, keypoint_id) correspond exactly.
// Positions and depths are double: sparse samples come from bundle adjustment, and are few.
struct KeypointSample {
  uint32_t keypoint_id = 0;
  float confidence = 0;  // normalised, [0, 1]
  double u = 0, v = 0;   // model-resolution pixel
  double depth = 0;      // z in chunk units
};

struct ImagePrediction {
  image_t image_id = kInvalidImageId;
  // False when the backbone could not place this image (it is then ignored, never guessed).
  bool registered = true;
  Rigid3d cam_from_chunk;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();  // at model resolution
  ModelToOriginal to_original;

  // Dense rasters, H x W of the chunk's model resolution (all empty for a sparse prediction).
  FloatRaster depth;
  FloatRaster confidence;             // raw, ConfidenceKind of the chunk
  FloatRaster confidence_normalized;  // [0, 1]
  MaskRaster valid;                   // 1 where depth is usable
  PointRaster points;                 // optional: the model's own point map, chunk frame
  ColorRaster colors;                 // optional: RGB at model resolution

  std::vector<KeypointSample> keypoints;  // sparse samples
  // Set by ChunkPrediction::Load when it left this image's rasters out: the point samples they
  // hold (H x W when dense, else the keypoints), so that callers can budget without reading them.
  size_t unread_samples = 0;

  bool IsDense() const { return depth.size() > 0; }
  // Camera centre in the chunk frame.
  Eigen::Vector3d CenterInChunk() const { return cam_from_chunk.Inverse().translation; }
  // X_chunk = chunk_from_cam * (depth * K^-1 [u, v, 1]).
  Eigen::Vector3d PointInChunk(double u, double v, double depth_value) const;
};

struct ChunkPrediction {
  chunk_t chunk_id = kInvalidChunkId;
  std::string backbone;
  int height = 0, width = 0;  // model resolution
  ScaleKind scale_kind = ScaleKind::kRelative;
  ConfidenceKind confidence_kind = ConfidenceKind::kOther;
  PixelConvention pixel_convention = PixelConvention::kIntegerCenters;
  std::vector<ImagePrediction> images;

  // Throws std::invalid_argument naming the image and field that violate the contract
  // (raster sizes, non-finite poses or intrinsics, normalised confidence outside [0, 1], ...).
  void Check() const;
  const ImagePrediction* FindImage(image_t image_id) const;
  size_t NumRegistered() const;

  // Binary file (magic G3ARPRED, versioned, size- and CRC-checked). Version 2 indexes each
  // image's rasters (with their own CRC-32), so Load can read the rasters of some images only:
  // the others keep their poses and intrinsics, with empty rasters and unread_samples set.
  // Version 1 files (read whole) still load.
  void Save(const std::filesystem::path& path) const;
  static ChunkPrediction Load(const std::filesystem::path& path);
  static ChunkPrediction Load(const std::filesystem::path& path, const std::set<image_t>& rasters_of);
};

}  // namespace g3ar
