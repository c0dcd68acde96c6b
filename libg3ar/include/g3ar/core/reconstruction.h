// The registered result: every placed image's camera and pose in a world frame, plus the merged
// point cloud. A reconstruction may hold several components (islands whose frames are not
// related); poses and points are only comparable within one component.
#pragma once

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

struct Reconstruction {
  std::vector<RegisteredImage> images;  // sorted by image id
  std::vector<ReconstructionComponent> components;

  // Merged points (world frame of their component).
  Eigen::Matrix<float, Eigen::Dynamic, 3, Eigen::RowMajor> points;
  Eigen::Matrix<uint8_t, Eigen::Dynamic, 3, Eigen::RowMajor> colors;  // zeros where unknown
  Eigen::VectorXf point_confidence;                                     // normalised, [0, 1]
  std::vector<image_t> point_image;                                     // image it came from
  std::vector<uint32_t> point_component;

  size_t NumImages() const { return images.size(); }
  size_t NumPoints() const { return static_cast<size_t>(points.rows()); }
  const RegisteredImage* FindImage(image_t image_id) const;
  // Consistent sizes (one colour, confidence, image and component per point), images sorted by
  // id, finite poses, components that exist; throws std::invalid_argument naming the problem.
  void Check() const;
  // Binary round trip of every field (docs/formats.md, "reconstruction.g3r").
  void Save(const std::filesystem::path& path) const;
  static Reconstruction Load(const std::filesystem::path& path);
};

}  // namespace g3ar
