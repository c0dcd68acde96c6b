#include "g3ar/io/colmap_binary.h"
#include "g3ar/io/colmap_text.h"
#include "g3ar/io/exports.h"
#include "g3ar/io/ply.h"
#include "helpers.h"

namespace g3ar::bindings {
namespace {

// (points (N, 3) float32, colors (N, 3) uint8, confidence (N,) or empty) of a cloud.
py::tuple CloudArrays(const PointCloud& cloud) {
  Eigen::Matrix<float, Eigen::Dynamic, 3, Eigen::RowMajor> points(cloud.points.size(), 3);
  Eigen::Matrix<uint8_t, Eigen::Dynamic, 3, Eigen::RowMajor> colors(cloud.points.size(), 3);
  for (size_t k = 0; k < cloud.points.size(); ++k) {
    points.row(k) = cloud.points[k].transpose();
    colors.row(k) = cloud.colors[k].transpose();
  }
  Eigen::VectorXf confidence = Eigen::Map<const Eigen::VectorXf>(cloud.confidence.data(), cloud.confidence.size());
  return py::make_tuple(points, colors, confidence);
}

}  // namespace

void BindIo(py::module_& m) {
  py::class_<ColmapImage> image(m, "ColmapImage", "One image of a COLMAP model (g3ar ids; written 1-based).");
  image.def(py::init<>())
      .def_readwrite("image_id", &ColmapImage::image_id)
      .def_readwrite("camera_id", &ColmapImage::camera_id)
      .def_readwrite("name", &ColmapImage::name)
      .def_readwrite("cam_from_world", &ColmapImage::cam_from_world)
      .def_readwrite("points2D", &ColmapImage::points2D)
      .def_readwrite("point3D_ids", &ColmapImage::point3D_ids);
  MakeDataclass(image);
  py::class_<ColmapPoint3D> point(m, "ColmapPoint3D", "One 3-D point of a COLMAP model with its track.");
  point.def(py::init<>())
      .def_readwrite("point3D_id", &ColmapPoint3D::point3D_id)
      .def_readwrite("xyz", &ColmapPoint3D::xyz)
      .def_readwrite("color", &ColmapPoint3D::color)
      .def_readwrite("error", &ColmapPoint3D::error)
      .def_readwrite("track", &ColmapPoint3D::track);
  MakeDataclass(point);
  m.def("colmap_camera_model", &ColmapCameraModel, py::arg("camera"),
        "COLMAP's model id a camera is written with (1 PINHOLE, 2 SIMPLE_RADIAL, 3 RADIAL, 4 OPENCV).");
  py::class_<PointCloudExportOptions> cloud_options(m, "PointCloudExportOptions");
  cloud_options.def(py::init<>())
      .def_readwrite("min_confidence", &PointCloudExportOptions::min_confidence)
      .def_readwrite("voxel_size", &PointCloudExportOptions::voxel_size)
      .def_readwrite("component", &PointCloudExportOptions::component)
      .def("check", &PointCloudExportOptions::Check);
  MakeDataclass(cloud_options);
  m.def(
      "export_point_cloud",
      [](const Reconstruction& reconstruction, const PointCloudExportOptions& options) {
        return CloudArrays(ExportPointCloud(reconstruction, options));
      },
      py::arg("reconstruction"), py::arg_v("options", PointCloudExportOptions(), "PointCloudExportOptions()"),
      "(points, colors, confidence) filtered by confidence and component, optionally one per voxel");
  py::enum_<ColmapFormat>(m, "ColmapFormat").value("text", ColmapFormat::kText).value("binary", ColmapFormat::kBinary);
  m.def("export_colmap_model", &ExportColmapModel, py::arg("folder"), py::arg("reconstruction"), py::arg("images"),
        py::arg("format"), py::arg("component") = 0,
        "One component as a COLMAP text or binary model (identical intrinsics share a camera).");
  m.def("write_nerfstudio_transforms", &WriteNerfstudioTransforms, py::arg("json_path"), py::arg("reconstruction"),
        py::arg("images"), py::arg("component") = 0);
  m.def("write_colmap_text_model", &WriteColmapTextModel, py::arg("folder"), py::arg("cameras"), py::arg("images"),
        py::arg("points") = std::vector<ColmapPoint3D>());
  m.def("write_colmap_binary_model", &WriteColmapBinaryModel, py::arg("folder"), py::arg("cameras"),
        py::arg("images"), py::arg("points") = std::vector<ColmapPoint3D>());
  m.def(
      "read_colmap_binary_model",
      [](const std::filesystem::path& folder) {
        ColmapModel model = ReadColmapBinaryModel(folder);
        return py::make_tuple(model.cameras, model.images, model.points);
      },
      py::arg("folder"), "(cameras, images, points) of a COLMAP binary model");
  m.def("read_ply",
        [](const std::filesystem::path& path) {
          return CloudArrays(ReadPly(path));
        },
        py::arg("path"), "(points (N, 3) float32, colors (N, 3) uint8, confidence (N,) or empty)");
  m.def("write_ply",
        [](const std::filesystem::path& path, const Eigen::Matrix<float, Eigen::Dynamic, 3, Eigen::RowMajor>& points,
           const Eigen::Matrix<uint8_t, Eigen::Dynamic, 3, Eigen::RowMajor>& colors,
           const std::optional<Eigen::VectorXf>& confidence) {
          PointCloud cloud;
          for (Eigen::Index k = 0; k < points.rows(); ++k) cloud.points.push_back(points.row(k).transpose());
          for (Eigen::Index k = 0; k < colors.rows(); ++k) cloud.colors.push_back(colors.row(k).transpose());
          if (confidence) cloud.confidence.assign(confidence->data(), confidence->data() + confidence->size());
          WritePly(path, cloud);
        },
        py::arg("path"), py::arg("points"), py::arg("colors"), py::arg("confidence") = py::none());
}

}  // namespace g3ar::bindings
