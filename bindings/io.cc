#include "g3ar/io/colmap_binary.h"
#include "g3ar/io/colmap_text.h"
#include "g3ar/io/crs.h"
#include "g3ar/io/exports.h"
#include "g3ar/io/las.h"
#include "g3ar/io/ply.h"
#include "helpers.h"

namespace g3ar::bindings {
namespace {

using RowsXd = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;
using ColorRows = Eigen::Matrix<uint8_t, Eigen::Dynamic, 3, Eigen::RowMajor>;

RowsXd Rows(const std::vector<Eigen::Vector3d>& points) {
  RowsXd rows(points.size(), 3);
  for (size_t k = 0; k < points.size(); ++k) rows.row(static_cast<Eigen::Index>(k)) = points[k].transpose();
  return rows;
}

ColorRows Colors(const std::vector<Eigen::Matrix<uint8_t, 3, 1>>& colors) {
  ColorRows rows(colors.size(), 3);
  for (size_t k = 0; k < colors.size(); ++k) rows.row(static_cast<Eigen::Index>(k)) = colors[k].transpose();
  return rows;
}

// (points (N, 3) float32, or float64 for a cloud with double coordinates, colors (N, 3) uint8,
// confidence (N,) or empty) of a cloud.
py::tuple CloudArrays(const PointCloud& cloud) {
  Eigen::VectorXf confidence = Eigen::Map<const Eigen::VectorXf>(cloud.confidence.data(), cloud.confidence.size());
  if (!cloud.precise_points.empty()) return py::make_tuple(Rows(cloud.precise_points), Colors(cloud.colors), confidence);
  Eigen::Matrix<float, Eigen::Dynamic, 3, Eigen::RowMajor> points(cloud.points.size(), 3);
  for (size_t k = 0; k < cloud.points.size(); ++k) points.row(k) = cloud.points[k].transpose();
  return py::make_tuple(points, Colors(cloud.colors), confidence);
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
  m.def(
      "read_colmap_text_model",
      [](const std::filesystem::path& folder) {
        ColmapModel model = ReadColmapTextModel(folder);
        return py::make_tuple(model.cameras, model.images, model.points);
      },
      py::arg("folder"), "(cameras, images, points) of a COLMAP text model");
  m.def(
      "read_las",
      [](const std::filesystem::path& path) {
        const LasCloud cloud = ReadLas(path);
        return py::make_tuple(Rows(cloud.points), Colors(cloud.colors), cloud.wkt);
      },
      py::arg("path"), "(points (N, 3) float64 in the file's CRS, colors (N, 3) uint8, the CRS's WKT) of a LAS 1.4 "
                       "file as g3ar writes it");
  m.def("utm_epsg_code", &UtmEpsgCode, py::arg("latitude"), py::arg("longitude"),
        "The EPSG code of the WGS 84 UTM zone of a position (326zz north, 327zz south; Norway, Svalbard).");
  py::class_<CrsTransform> crs(m, "CrsTransform",
                               "A local ENU frame (origin lat, lon, height above mean sea level) mapped to UTM or an "
                               "EPSG CRS through PROJ, point by point.");
  crs.def(py::init<const Eigen::Vector3d&, const std::string&>(), py::arg("origin"), py::arg("crs") = "utm")
      .def(
          "from_enu",
          [](const CrsTransform& transform, const RowsXd& enu) {
            std::vector<Eigen::Vector3d> points(static_cast<size_t>(enu.rows()));
            for (Eigen::Index k = 0; k < enu.rows(); ++k) points[static_cast<size_t>(k)] = enu.row(k).transpose();
            return Rows(transform.FromEnu(points));
          },
          py::arg("enu"), py::call_guard<py::gil_scoped_release>(), "(N, 3) ENU metres -> (N, 3) in the CRS")
      .def_property_readonly("origin", &CrsTransform::origin)
      .def_property_readonly("definition", &CrsTransform::definition)
      .def_property_readonly("name", &CrsTransform::name)
      .def_property_readonly("horizontal_epsg", &CrsTransform::horizontal_epsg)
      .def_property_readonly("vertical_datum", &CrsTransform::vertical_datum)
      .def_property_readonly("wkt1", &CrsTransform::wkt1)
      .def_property_readonly("wkt2", &CrsTransform::wkt2)
      .def("__repr__", [](const CrsTransform& t) { return "CrsTransform(" + t.definition() + ")"; });
  m.def("read_ply",
        [](const std::filesystem::path& path) {
          return CloudArrays(ReadPly(path));
        },
        py::arg("path"),
        "(points (N, 3) float32, or float64 for a PLY with double coordinates, colors (N, 3) uint8, confidence (N,) "
        "or empty)");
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
