#include "g3ar/io/ply.h"
#include "helpers.h"

namespace g3ar::bindings {

void BindIo(py::module_& m) {
  m.def("read_ply",
        [](const std::filesystem::path& path) {
          const PointCloud cloud = ReadPly(path);
          Eigen::Matrix<float, Eigen::Dynamic, 3, Eigen::RowMajor> points(cloud.points.size(), 3);
          Eigen::Matrix<uint8_t, Eigen::Dynamic, 3, Eigen::RowMajor> colors(cloud.points.size(), 3);
          for (size_t k = 0; k < cloud.points.size(); ++k) {
            points.row(k) = cloud.points[k].transpose();
            colors.row(k) = cloud.colors[k].transpose();
          }
          Eigen::VectorXf confidence = Eigen::Map<const Eigen::VectorXf>(cloud.confidence.data(), cloud.confidence.size());
          return py::make_tuple(points, colors, confidence);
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
