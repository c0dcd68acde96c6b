// Exports of a Reconstruction for other tools: a COLMAP model (text or binary), the point cloud as
// PLY (confidence filter, voxel downsampling) and nerfstudio's transforms.json (3DGS / NeRF
// training); ExportReconstruction picks one by format name (`g3ar export --format`).
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>

#include "g3ar/core/image_collection.h"
#include "g3ar/core/reconstruction.h"
#include "g3ar/io/crs.h"
#include "g3ar/io/ply.h"

namespace g3ar {

struct PointCloudExportOptions {
  float min_confidence = 0.0f;  // keep points with normalised confidence >= this
  double voxel_size = 0.0;      // > 0: one point per occupied voxel (world units), else all points
  // Only this component's points (several components have unrelated frames); unset: component 0.
  std::optional<uint32_t> component;
  void Check() const;
};

// The reconstruction's points, filtered, and per voxel averaged (position, colour) with the
// highest confidence kept.
PointCloud ExportPointCloud(const Reconstruction& reconstruction, const PointCloudExportOptions& options = {});

enum class ColmapFormat { kText, kBinary };

// One component as a COLMAP model in `folder`: identical intrinsics share a camera (ids in order
// of first use), image ids and names from the collection, poses as registered, the sparse points
// (points3D) with their tracks and each image's observations as its 2-D points. Throws
// std::invalid_argument for a component with no images.
void ExportColmapModel(const std::filesystem::path& folder, const Reconstruction& reconstruction,
                       const ImageCollection& images, ColmapFormat format, uint32_t component = 0);

// nerfstudio transforms.json for one component: camera_model OPENCV, per frame file_path (images
// folder relative to the json file's folder), transform_matrix (camera-to-world, OpenGL axes: the
// y and z axes of OpenCV's camera flipped), fl_x fl_y cx cy (COLMAP's pixel-centre convention)
// w h k1 k2 p1 p2; with sparse points, ply_file_path names STEM_sparse.ply beside the json (written
// too), which nerfstudio's splatfacto starts from. Throws std::invalid_argument for a component
// with no images.
void WriteNerfstudioTransforms(const std::filesystem::path& json_path, const Reconstruction& reconstruction,
                               const ImageCollection& images, uint32_t component = 0);

enum class ExportFormat { kColmapText, kColmapBinary, kPly, kNerfstudio, kLas };
const char* ExportFormatName(ExportFormat format);  // colmap-text | colmap-binary | ply | nerfstudio | las
ExportFormat ExportFormatFromName(const std::string& name);

struct PointExportOptions {
  float min_confidence = 0.0f;  // normalised confidence a point needs
  double voxel_size = 0.0;      // world units (metres when georeferenced); 0: every point
};

// A georeferenced export's CRS: `transform` maps the component's ENU frame to it exactly (the
// point clouds, point by point), `similarity` comes closest to that map over the component (what
// moves a COLMAP model's camera poses and sparse points, which must stay a consistent model).
struct ExportCrs {
  const CrsTransform* transform = nullptr;
  CrsSimilarity similarity;
};

// The component's images and sparse points moved by `crs_from_world` (COLMAP models in a CRS).
Reconstruction TransformedComponent(const Reconstruction& reconstruction, uint32_t component, const Sim3d& crs_from_world);

// Writes `component` of the reconstruction in `format` to `out` (a folder for COLMAP, a file
// otherwise; parent folders are made) and returns the path written: in the component's own frame
// without `crs`, else in that CRS (COLMAP, PLY with double coordinates, LAS). LAS needs a CRS;
// nerfstudio's transforms.json stays in the local frame. Throws std::invalid_argument for a
// component that does not exist or a format and CRS that do not go together.
std::filesystem::path ExportReconstruction(ExportFormat format, const std::filesystem::path& out,
                                           const Reconstruction& reconstruction, const ImageCollection& images,
                                           uint32_t component, const PointExportOptions& points = {},
                                           const ExportCrs* crs = nullptr);

}  // namespace g3ar
