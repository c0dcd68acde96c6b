#include "g3ar/io/exports.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <fstream>
#include <unordered_map>

#include <nlohmann/json.hpp>

#include "g3ar/core/enum_names.h"
#include "g3ar/core/atomic_file.h"
#include "g3ar/core/error.h"
#include "g3ar/io/colmap_binary.h"
#include "g3ar/io/colmap_text.h"
#include "g3ar/io/las.h"

namespace g3ar {
namespace fs = std::filesystem;

void PointCloudExportOptions::Check() const {
  G3AR_CHECK_ARG(std::isfinite(min_confidence) && min_confidence >= 0 && min_confidence <= 1,
                 "min_confidence must be in [0, 1], got {}", min_confidence);
  G3AR_CHECK_ARG(std::isfinite(voxel_size) && voxel_size >= 0, "voxel_size must be >= 0, got {}", voxel_size);
}

PointCloud ExportPointCloud(const Reconstruction& reconstruction, const PointCloudExportOptions& options) {
  options.Check();
  const size_t n = reconstruction.NumPoints();
  const uint32_t component = options.component.value_or(0);
  const bool has_colors = static_cast<size_t>(reconstruction.colors.rows()) == n;
  const bool has_confidence = static_cast<size_t>(reconstruction.point_confidence.size()) == n;
  const bool has_component = reconstruction.point_component.size() == n;
  struct Voxel {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    Eigen::Vector3d color = Eigen::Vector3d::Zero();
    float confidence = 0;
    size_t count = 0;
  };
  std::unordered_map<uint64_t, size_t> voxel_of;
  std::vector<Voxel> voxels;
  PointCloud cloud;
  for (size_t k = 0; k < n; ++k) {
    if (has_component && reconstruction.point_component[k] != component) continue;
    const float confidence = has_confidence ? reconstruction.point_confidence[k] : 1.0f;
    if (confidence < options.min_confidence) continue;
    const Eigen::Vector3f p = reconstruction.points.row(k).transpose();
    if (!p.allFinite()) continue;
    const Eigen::Matrix<uint8_t, 3, 1> color =
        has_colors ? Eigen::Matrix<uint8_t, 3, 1>(reconstruction.colors.row(k).transpose())
                   : Eigen::Matrix<uint8_t, 3, 1>::Zero();
    if (options.voxel_size <= 0) {
      cloud.points.push_back(p);
      cloud.colors.push_back(color);
      if (has_confidence) cloud.confidence.push_back(confidence);
      continue;
    }
    // 21 bits per axis around the origin: +-2^20 voxels.
    const Eigen::Vector3d cell = (p.cast<double>() / options.voxel_size).array().floor();
    G3AR_CHECK_ARG((cell.array().abs() < (1 << 20)).all(), "point {} lies too far out for voxel size {}", k,
                   options.voxel_size);
    const auto index = [&](int axis) { return static_cast<uint64_t>(static_cast<int64_t>(cell[axis]) + (1 << 20)); };
    const uint64_t key = (index(0) << 42) | (index(1) << 21) | index(2);
    const auto [it, inserted] = voxel_of.emplace(key, voxels.size());
    if (inserted) voxels.emplace_back();
    Voxel& voxel = voxels[it->second];
    voxel.sum += p.cast<double>();
    voxel.color += color.cast<double>();
    voxel.confidence = std::max(voxel.confidence, confidence);
    ++voxel.count;
  }
  for (const Voxel& voxel : voxels) {
    cloud.points.push_back((voxel.sum / static_cast<double>(voxel.count)).cast<float>());
    cloud.colors.push_back((voxel.color / static_cast<double>(voxel.count)).array().round().cast<uint8_t>());
    if (has_confidence) cloud.confidence.push_back(voxel.confidence);
  }
  return cloud;
}

void ExportColmapModel(const fs::path& folder, const Reconstruction& reconstruction, const ImageCollection& images,
                       ColmapFormat format, uint32_t component) {
  std::vector<Camera> cameras;
  std::vector<ColmapImage> colmap_images;
  for (const RegisteredImage& image : reconstruction.images) {
    if (image.component != component) continue;
    const Camera camera = image.camera.WithConvention(PixelConvention::kIntegerCenters);
    const auto same = [&](const Camera& c) {
      return c.width == camera.width && c.height == camera.height && c.fx == camera.fx && c.fy == camera.fy &&
             c.cx == camera.cx && c.cy == camera.cy && c.k1 == camera.k1 && c.k2 == camera.k2;
    };
    auto it = std::find_if(cameras.begin(), cameras.end(), same);
    if (it == cameras.end()) {
      cameras.push_back(camera);
      cameras.back().camera_id = static_cast<camera_t>(cameras.size() - 1);
      it = cameras.end() - 1;
    }
    ColmapImage colmap_image;
    colmap_image.image_id = image.image_id;
    colmap_image.camera_id = it->camera_id;
    colmap_image.name = images.Image(image.image_id).name;
    colmap_image.cam_from_world = image.cam_from_world;
    colmap_images.push_back(colmap_image);
  }
  G3AR_CHECK_ARG(!colmap_images.empty(), "component {} has no registered images to export", component);
  // The component's sparse points: each observation becomes a 2-D point of its image.
  std::unordered_map<image_t, size_t> index_of;
  for (size_t k = 0; k < colmap_images.size(); ++k) index_of.emplace(colmap_images[k].image_id, k);
  std::vector<ColmapPoint3D> points;
  for (const SparsePoint& sparse : reconstruction.sparse_points) {
    if (sparse.component != component) continue;
    ColmapPoint3D point;
    point.point3D_id = points.size();
    point.xyz = sparse.position;
    point.color = sparse.color;
    point.error = sparse.error_px;
    for (const PointObservation& observation : sparse.track) {
      ColmapImage& image = colmap_images[index_of.at(observation.image_id)];
      point.track.emplace_back(observation.image_id, static_cast<uint32_t>(image.points2D.size()));
      image.points2D.push_back(observation.pixel.cast<double>());
      image.point3D_ids.push_back(static_cast<int64_t>(point.point3D_id));
    }
    points.push_back(std::move(point));
  }
  if (format == ColmapFormat::kText) {
    WriteColmapTextModel(folder, cameras, colmap_images, points);
  } else {
    WriteColmapBinaryModel(folder, cameras, colmap_images, points);
  }
}

void WriteNerfstudioTransforms(const fs::path& json_path, const Reconstruction& reconstruction,
                               const ImageCollection& images, uint32_t component) {
  nlohmann::ordered_json json;
  json["camera_model"] = "OPENCV";
  nlohmann::ordered_json frames = nlohmann::ordered_json::array();
  const fs::path base = json_path.parent_path().empty() ? fs::current_path() : fs::absolute(json_path.parent_path());
  for (const RegisteredImage& image : reconstruction.images) {
    if (image.component != component) continue;
    const Camera camera = image.camera.WithConvention(PixelConvention::kHalfCenters);
    // OpenCV camera (x right, y down, z forward) -> OpenGL camera (x right, y up, z back).
    Eigen::Matrix4d world_from_cam = image.cam_from_world.Inverse().ToMatrix();
    world_from_cam.col(1) *= -1.0;
    world_from_cam.col(2) *= -1.0;
    nlohmann::ordered_json frame;
    frame["file_path"] = fs::relative(fs::absolute(images.ImagePath(image.image_id)), base).generic_string();
    nlohmann::ordered_json matrix = nlohmann::ordered_json::array();
    for (int r = 0; r < 4; ++r) {
      matrix.push_back({world_from_cam(r, 0), world_from_cam(r, 1), world_from_cam(r, 2), world_from_cam(r, 3)});
    }
    frame["transform_matrix"] = matrix;
    frame["fl_x"] = camera.fx;
    frame["fl_y"] = camera.fy;
    frame["cx"] = camera.cx;
    frame["cy"] = camera.cy;
    frame["w"] = camera.width;
    frame["h"] = camera.height;
    frame["k1"] = camera.k1;
    frame["k2"] = camera.k2;
    frame["p1"] = 0.0;
    frame["p2"] = 0.0;
    frames.push_back(frame);
  }
  G3AR_CHECK_ARG(!frames.empty(), "component {} has no registered images to export", component);
  json["frames"] = frames;
  // The sparse points beside it, for splatfacto's initialisation (nerfstudio's ply_file_path).
  PointCloud sparse;
  for (const SparsePoint& point : reconstruction.sparse_points) {
    if (point.component != component) continue;
    sparse.points.push_back(point.position.cast<float>());
    sparse.colors.emplace_back(point.color[0], point.color[1], point.color[2]);
  }
  if (!sparse.points.empty()) {
    const fs::path ply = json_path.parent_path() / (json_path.stem().string() + "_sparse.ply");
    WritePly(ply, sparse);
    json["ply_file_path"] = ply.filename().string();
  }
  WriteFileAtomically(json_path, json.dump(2) + "\n");
}

const char* ExportFormatName(ExportFormat format) {
  switch (format) {
    case ExportFormat::kColmapText:
      return "colmap-text";
    case ExportFormat::kColmapBinary:
      return "colmap-binary";
    case ExportFormat::kPly:
      return "ply";
    case ExportFormat::kNerfstudio:
      return "nerfstudio";
    case ExportFormat::kLas:
      return "las";
  }
  return "unknown";
}

ExportFormat ExportFormatFromName(const std::string& name) {
  return EnumFromName(name,
                      std::array{ExportFormat::kColmapText, ExportFormat::kColmapBinary, ExportFormat::kPly,
                                 ExportFormat::kNerfstudio, ExportFormat::kLas},
                      &ExportFormatName, "export format");
}

Reconstruction TransformedComponent(const Reconstruction& reconstruction, uint32_t component, const Sim3d& crs_from_world) {
  Reconstruction moved;
  moved.components = reconstruction.components;
  for (const RegisteredImage& image : reconstruction.images) {
    if (image.component != component) continue;
    moved.images.push_back(image);
    moved.images.back().cam_from_world = crs_from_world.TransformCameraPose(image.cam_from_world);
  }
  for (const SparsePoint& point : reconstruction.sparse_points) {
    if (point.component != component) continue;
    moved.sparse_points.push_back(point);
    moved.sparse_points.back().position = crs_from_world * point.position;
  }
  return moved;
}

fs::path ExportReconstruction(ExportFormat format, const fs::path& out, const Reconstruction& reconstruction,
                              const ImageCollection& images, uint32_t component, const PointExportOptions& points,
                              const ExportCrs* crs) {
  G3AR_CHECK_ARG(component < reconstruction.components.size(), "component {} does not exist (the model has {})",
                 component, reconstruction.components.size());
  G3AR_CHECK_ARG(crs == nullptr || crs->transform != nullptr, "an export CRS needs its transform");
  const auto point_cloud = [&] {
    PointCloudExportOptions options;
    options.min_confidence = points.min_confidence;
    options.voxel_size = points.voxel_size;
    options.component = component;
    PointCloud cloud = ExportPointCloud(reconstruction, options);
    if (crs != nullptr) {
      std::vector<Eigen::Vector3d> enu(cloud.points.size());
      for (size_t k = 0; k < enu.size(); ++k) enu[k] = cloud.points[k].cast<double>();
      cloud.precise_points = crs->transform->FromEnu(enu);
    }
    return cloud;
  };
  switch (format) {
    case ExportFormat::kColmapText:
    case ExportFormat::kColmapBinary: {
      const ColmapFormat colmap = format == ExportFormat::kColmapText ? ColmapFormat::kText : ColmapFormat::kBinary;
      if (crs == nullptr) {
        ExportColmapModel(out, reconstruction, images, colmap, component);
      } else {
        ExportColmapModel(out, TransformedComponent(reconstruction, component, crs->similarity.crs_from_world), images,
                          colmap, component);
      }
      break;
    }
    case ExportFormat::kPly:
      if (out.has_parent_path()) fs::create_directories(out.parent_path());
      WritePly(out, point_cloud());
      break;
    case ExportFormat::kLas: {
      G3AR_CHECK_ARG(crs != nullptr, "LAS exports are georeferenced: give a CRS (--crs utm or EPSG:<code>); "
                     "PLY holds the local frame");
      PointCloud cloud = point_cloud();
      LasCloud las;
      las.points = std::move(cloud.precise_points);
      las.colors = std::move(cloud.colors);
      las.wkt = crs->transform->wkt1();
      if (out.has_parent_path()) fs::create_directories(out.parent_path());
      WriteLas(out, las);
      break;
    }
    case ExportFormat::kNerfstudio:
      G3AR_CHECK_ARG(crs == nullptr, "nerfstudio's transforms.json stays in the local frame (--crs enu)");
      if (out.has_parent_path()) fs::create_directories(out.parent_path());
      WriteNerfstudioTransforms(out, reconstruction, images, component);
      break;
  }
  return out;
}

}  // namespace g3ar
