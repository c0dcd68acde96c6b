// The registered result: every placed image's camera and pose in a world frame, plus the merged
// point cloud. A reconstruction may hold several components (islands whose frames are not
// related); poses and points are only comparable within one component.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <vector>

#include <Eigen/Core>

#include "g3ar/core/camera.h"
#include "g3ar/core/rigid3.h"
#include "g3ar/core/types.h"

namespace g3ar {

struct RegisteredImage {
  image_t image_id = kInvalidImageId;
  Camera camera;            // intrinsics in pixels of the original image
  Rigid3d cam_from_world;   // in the component's world frame and units
  chunk_t source_chunk = kInvalidChunkId;  // the chunk whose prediction placed it
  uint32_t component = 0;

  Eigen::Vector3d ProjectionCenter() const { return cam_from_world.Inverse().translation; }
};

struct ReconstructionComponent {
  chunk_t reference_chunk = kInvalidChunkId;  // its world frame is this chunk's frame
  std::vector<chunk_t> chunks;
  size_t num_images = 0;
};

// One observation of a sparse point: a keypoint of a registered image.
struct PointObservation {
  image_t image_id = kInvalidImageId;
  uint32_t keypoint = 0;  // index into the image's features (features/feature_store.h)
  Eigen::Vector2f pixel = Eigen::Vector2f::Zero();  // first pixel centre at (0, 0)
};

// A point of the global refinement (refine/): a track of verified matches, triangulated.
struct SparsePoint {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  // world frame of its component
  std::array<uint8_t, 3> color{};                       // RGB, zeros where unknown
  double error_px = 0;                                  // mean reprojection error of the track
  uint32_t component = 0;
  std::vector<PointObservation> track;  // two or more images of the component, one keypoint each
};

struct Reconstruction {
  std::vector<RegisteredImage> images;  // sorted by image id
  std::vector<ReconstructionComponent> components;

  // Merged points (world frame of their component).
  Eigen::Matrix<float, Eigen::Dynamic, 3, Eigen::RowMajor> points;
  Eigen::Matrix<uint8_t, Eigen::Dynamic, 3, Eigen::RowMajor> colors;  // zeros where unknown
  Eigen::VectorXf point_confidence;                                     // normalised, [0, 1]
  std::vector<image_t> point_image;                                     // image it came from
  std::vector<uint32_t> point_component;

  // Sparse points with their tracks (empty unless the global refinement ran): what a COLMAP
  // model's points3D holds.
  std::vector<SparsePoint> sparse_points;

  size_t NumImages() const { return images.size(); }
  size_t NumPoints() const { return static_cast<size_t>(points.rows()); }
  const RegisteredImage* FindImage(image_t image_id) const;
  // Consistent sizes (one colour, confidence, image and component per point), images sorted by
  // id, finite poses, components that exist, sparse points whose tracks name registered images
  // of their component; throws std::invalid_argument naming the problem.
  void Check() const;
  // Binary round trip of every field (docs/formats.md, "reconstruction.g3r").
  void Save(const std::filesystem::path& path) const;
  static Reconstruction Load(const std::filesystem::path& path);
};

}  // namespace g3ar
