#include <sstream>

#include "g3ar/core/atomic_file.h"
#include "g3ar/core/camera.h"
#include "g3ar/core/image_collection.h"
#include "g3ar/core/image_metadata.h"
#include "g3ar/core/logging.h"
#include "g3ar/core/progress.h"
#include "g3ar/core/reconstruction.h"
#include "g3ar/core/rigid3.h"
#include "g3ar/core/sim3.h"
#include "helpers.h"

namespace g3ar::bindings {
namespace {

template <typename T>
std::string Repr(const T& value) {
  std::ostringstream stream;
  stream << value;
  return stream.str();
}

Eigen::Matrix3d AsRotationMatrix(const py::object& rotation) {
  const Eigen::MatrixXd values = rotation.cast<Eigen::MatrixXd>();
  if (values.rows() == 3 && values.cols() == 3) return ProjectToRotation(values);
  G3AR_THROW_ARG("rotation must be a 3x3 matrix (use from_quat_wxyz / from_quat_xyzw "
                 "for quaternions), got shape {}x{}",
                 values.rows(), values.cols());
}

// Applies a transform to one point (3,) or to points (N, 3).
template <typename Transform>
py::object ApplyToPoints(const Transform& transform, const Eigen::MatrixXd& points) {
  if (points.rows() == 3 && points.cols() == 1) {
    return py::cast(Eigen::Vector3d(transform * Eigen::Vector3d(points.col(0))));
  }
  G3AR_CHECK_ARG(points.cols() == 3, "points must have shape (3,) or (N, 3), got ({}, {})",
                 points.rows(), points.cols());
  using RowPoints = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;
  RowPoints out = transform.TransformPoints(points);
  return py::cast(std::move(out));
}

void BindTransforms(py::module_& m) {
  py::class_<Rigid3d> rigid(m, "Rigid3d",
                            "Rigid transform b_from_a: x_b = R x_a + t. Compose with *, right to "
                            "left: c_from_a = c_from_b * b_from_a.");
  rigid.def(py::init<>())
      .def(py::init([](const py::object& rotation, const Eigen::Vector3d& translation) {
             return Rigid3d(Eigen::Quaterniond(AsRotationMatrix(rotation)), translation);
           }),
           py::arg("rotation"), py::arg("translation"), "From a 3x3 rotation matrix and t.")
      .def_static("from_quat_wxyz",
                  [](const Eigen::Vector4d& q, const Eigen::Vector3d& t) {
                    return Rigid3d(QuaternionFromWxyz(q), t);
                  },
                  py::arg("quat_wxyz"), py::arg("translation"))
      .def_static("from_quat_xyzw",
                  [](const Eigen::Vector4d& q, const Eigen::Vector3d& t) {
                    return Rigid3d(QuaternionFromXyzw(q), t);
                  },
                  py::arg("quat_xyzw"), py::arg("translation"))
      .def_static("from_matrix", &Rigid3d::FromMatrix, py::arg("matrix"), "From 3x4 or 4x4.")
      .def_property(
          "rotation", [](const Rigid3d& r) { return Eigen::Matrix3d(r.rotation.toRotationMatrix()); },
          [](Rigid3d& r, const py::object& rotation) {
            r.rotation = Eigen::Quaterniond(AsRotationMatrix(rotation));
          },
          "3x3 rotation matrix")
      .def_property_readonly("quat_wxyz", [](const Rigid3d& r) { return QuaternionToWxyz(r.rotation); })
      .def_property_readonly("quat_xyzw", [](const Rigid3d& r) { return QuaternionToXyzw(r.rotation); })
      .def_readwrite("translation", &Rigid3d::translation)
      .def("matrix", &Rigid3d::ToMatrix, "4x4 homogeneous matrix")
      .def("matrix3x4", &Rigid3d::ToMatrix3x4)
      .def("inverse", &Rigid3d::Inverse)
      .def("__mul__", [](const Rigid3d& a, const Rigid3d& b) { return a * b; }, py::is_operator())
      .def("__mul__", [](const Rigid3d& a, const Eigen::MatrixXd& x) { return ApplyToPoints(a, x); },
           py::is_operator())
      .def("__repr__", &Repr<Rigid3d>)
      .def(py::pickle(
          [](const Rigid3d& r) { return py::make_tuple(QuaternionToWxyz(r.rotation), r.translation); },
          [](const py::tuple& state) {
            return Rigid3d(QuaternionFromWxyz(state[0].cast<Eigen::Vector4d>()),
                           state[1].cast<Eigen::Vector3d>());
          }));

  py::class_<Sim3d> sim(m, "Sim3d",
                        "Similarity b_from_a: x_b = s R x_a + t. Compose with *, right to left.");
  sim.def(py::init<>())
      .def(py::init([](double scale, const py::object& rotation, const Eigen::Vector3d& translation) {
             return Sim3d(scale, Eigen::Quaterniond(AsRotationMatrix(rotation)), translation);
           }),
           py::arg("scale"), py::arg("rotation"), py::arg("translation"))
      .def(py::init<const Rigid3d&>(), py::arg("rigid"))
      .def_static("from_quat_wxyz",
                  [](double s, const Eigen::Vector4d& q, const Eigen::Vector3d& t) {
                    return Sim3d(s, QuaternionFromWxyz(q), t);
                  },
                  py::arg("scale"), py::arg("quat_wxyz"), py::arg("translation"))
      .def_static("from_quat_xyzw",
                  [](double s, const Eigen::Vector4d& q, const Eigen::Vector3d& t) {
                    return Sim3d(s, QuaternionFromXyzw(q), t);
                  },
                  py::arg("scale"), py::arg("quat_xyzw"), py::arg("translation"))
      .def_static("from_matrix", &Sim3d::FromMatrix, py::arg("matrix"))
      .def_property(
          "scale", [](const Sim3d& s) { return s.scale; },
          [](Sim3d& s, double value) { s = Sim3d(value, s.rotation, s.translation); })
      .def_property(
          "rotation", [](const Sim3d& s) { return Eigen::Matrix3d(s.rotation.toRotationMatrix()); },
          [](Sim3d& s, const py::object& rotation) {
            s.rotation = Eigen::Quaterniond(AsRotationMatrix(rotation));
          })
      .def_property_readonly("quat_wxyz", [](const Sim3d& s) { return QuaternionToWxyz(s.rotation); })
      .def_property_readonly("quat_xyzw", [](const Sim3d& s) { return QuaternionToXyzw(s.rotation); })
      .def_readwrite("translation", &Sim3d::translation)
      .def("matrix", &Sim3d::ToMatrix)
      .def("matrix3x4", &Sim3d::ToMatrix3x4)
      .def("inverse", &Sim3d::Inverse)
      .def("transform_camera_pose", &Sim3d::TransformCameraPose, py::arg("cam_from_a"),
           "cam_from_b for a camera pose cam_from_a, with this transform b_from_a.")
      .def("__mul__", [](const Sim3d& a, const Sim3d& b) { return a * b; }, py::is_operator())
      .def("__mul__", [](const Sim3d& a, const Eigen::MatrixXd& x) { return ApplyToPoints(a, x); },
           py::is_operator())
      .def("__repr__", &Repr<Sim3d>)
      .def(py::pickle(
          [](const Sim3d& s) {
            return py::make_tuple(s.scale, QuaternionToWxyz(s.rotation), s.translation);
          },
          [](const py::tuple& state) {
            return Sim3d(state[0].cast<double>(), QuaternionFromWxyz(state[1].cast<Eigen::Vector4d>()),
                         state[2].cast<Eigen::Vector3d>());
          }));
}

void BindCamera(py::module_& m) {
  py::enum_<PixelConvention> convention(m, "PixelConvention");
  convention.value("integer_centers", PixelConvention::kIntegerCenters)
      .value("half_centers", PixelConvention::kHalfCenters);
  AcceptStringNames(convention, &PixelConventionFromName, &PixelConventionName);

  py::class_<Camera> camera(m, "Camera", "Pinhole camera with optional radial distortion (k1, k2).");
  camera.def(py::init<>())
      .def_readwrite("camera_id", &Camera::camera_id)
      .def_readwrite("width", &Camera::width)
      .def_readwrite("height", &Camera::height)
      .def_readwrite("fx", &Camera::fx)
      .def_readwrite("fy", &Camera::fy)
      .def_readwrite("cx", &Camera::cx)
      .def_readwrite("cy", &Camera::cy)
      .def_readwrite("k1", &Camera::k1)
      .def_readwrite("k2", &Camera::k2)
      .def_readwrite("convention", &Camera::convention)
      .def_static("from_field_of_view", &Camera::FromFieldOfView, py::arg("width"), py::arg("height"),
                  py::arg("horizontal_fov_deg"),
                  py::arg_v("convention", PixelConvention::kIntegerCenters, "PixelConvention.integer_centers"))
      .def_static("from_K", &Camera::FromK, py::arg("K"), py::arg("width"), py::arg("height"),
                  py::arg_v("convention", PixelConvention::kIntegerCenters, "PixelConvention.integer_centers"))
      .def("K", &Camera::K)
      .def("check", &Camera::Check)
      .def("img_from_cam", &Camera::ImgFromCam, py::arg("point_in_cam"))
      .def("cam_from_img", &Camera::CamFromImg, py::arg("pixel"))
      .def("rescaled", &Camera::Rescaled, py::arg("scale_x"), py::arg("scale_y"), py::arg("new_width"),
           py::arg("new_height"))
      .def("with_convention", &Camera::WithConvention, py::arg("convention"));
  MakeDataclass(camera);
}

void BindImageCollection(py::module_& m) {
  py::class_<GpsPosition> gps(m, "GpsPosition");
  gps.def(py::init<>())
      .def_readwrite("latitude", &GpsPosition::latitude)
      .def_readwrite("longitude", &GpsPosition::longitude)
      .def_readwrite("altitude", &GpsPosition::altitude);
  MakeDataclass(gps);
  py::class_<IntrinsicsPrior> prior(m, "IntrinsicsPrior");
  prior.def(py::init<>())
      .def_readwrite("fx", &IntrinsicsPrior::fx)
      .def_readwrite("fy", &IntrinsicsPrior::fy)
      .def_readwrite("cx", &IntrinsicsPrior::cx)
      .def_readwrite("cy", &IntrinsicsPrior::cy)
      .def_readwrite("focal_mm", &IntrinsicsPrior::focal_mm)
      .def_readwrite("focal_35mm", &IntrinsicsPrior::focal_35mm)
      .def_readwrite("sensor_width_mm", &IntrinsicsPrior::sensor_width_mm);
  MakeDataclass(prior);
  py::class_<ImageInfo> info(m, "ImageInfo");
  info.def(py::init<>())
      .def_readwrite("image_id", &ImageInfo::image_id)
      .def_readwrite("name", &ImageInfo::name)
      .def_readwrite("sequence_id", &ImageInfo::sequence_id)
      .def_readwrite("frame", &ImageInfo::frame)
      .def_readwrite("has_frame", &ImageInfo::has_frame)
      .def_readwrite("timestamp", &ImageInfo::timestamp)
      .def_readwrite("gps", &ImageInfo::gps)
      .def_readwrite("intrinsics", &ImageInfo::intrinsics)
      .def_readwrite("attitude_deg", &ImageInfo::attitude_deg);
  MakeDataclass(info);

  py::class_<ImageCollectionOptions> options(m, "ImageCollectionOptions");
  options.def(py::init<>())
      .def_readwrite("require_files", &ImageCollectionOptions::require_files)
      .def_readwrite("read_metadata", &ImageCollectionOptions::read_metadata)
      .def_readwrite("extensions", &ImageCollectionOptions::extensions);
  MakeDataclass(options);

  py::class_<ImageCollection>(m, "ImageCollection",
                              "The survey's images: one id space, flights, frame order, priors.")
      .def(py::init<>())
      .def_static("from_folders", &ImageCollection::FromFolders, py::arg("images_root"),
                  py::arg_v("options", ImageCollectionOptions(), "ImageCollectionOptions()"))
      .def_static("from_manifest", &ImageCollection::FromManifest, py::arg("manifest_csv"),
                  py::arg("images_root"), py::arg_v("options", ImageCollectionOptions(), "ImageCollectionOptions()"))
      .def_static("from_dataset", &ImageCollection::FromDataset, py::arg("dataset_root"),
                  py::arg_v("options", ImageCollectionOptions(), "ImageCollectionOptions()"))
      .def_static("from_images", &ImageCollection::FromImages, py::arg("images"),
                  py::arg("sequence_names"), py::arg("images_root") = std::filesystem::path())
      .def_property_readonly("num_images", &ImageCollection::NumImages)
      .def_property_readonly("num_sequences", &ImageCollection::NumSequences)
      .def_property_readonly("images", &ImageCollection::images)
      .def_property_readonly("sequence_names", &ImageCollection::sequence_names)
      .def_property_readonly("images_root", &ImageCollection::images_root)
      .def("image", &ImageCollection::Image, py::arg("image_id"))
      .def("sequence_images", &ImageCollection::SequenceImages, py::arg("sequence_id"))
      .def("find_image", &ImageCollection::FindImage, py::arg("name"))
      .def("label", &ImageCollection::Label, py::arg("image_id"), "\"12 (nadir/IMG_0482.JPG)\": as logs name an image")
      .def("image_path", &ImageCollection::ImagePath, py::arg("image_id"))
      .def("write_manifest", &ImageCollection::WriteManifest, py::arg("manifest_csv"))
      .def("__len__", &ImageCollection::NumImages)
      .def("__repr__", [](const ImageCollection& c) {
        return "ImageCollection(num_images=" + std::to_string(c.NumImages()) +
               ", num_sequences=" + std::to_string(c.NumSequences()) + ")";
      });
  m.def("parse_datetime", &ParseDateTime, py::arg("text"),
        "Seconds since 1970-01-01 UTC of an ISO 8601 or EXIF date-time.");
  m.def("format_datetime", &FormatDateTime, py::arg("seconds_since_epoch"));
}

void BindImageMetadata(py::module_& m) {
  py::class_<ImageMetadata> metadata(m, "ImageMetadata", "What a photo's EXIF/XMP says (JPEG, TIFF or PNG).");
  metadata.def(py::init<>())
      .def_readwrite("width", &ImageMetadata::width)
      .def_readwrite("height", &ImageMetadata::height)
      .def_readwrite("make", &ImageMetadata::make)
      .def_readwrite("model", &ImageMetadata::model)
      .def_readwrite("timestamp", &ImageMetadata::timestamp)
      .def_readwrite("gps", &ImageMetadata::gps)
      .def_readwrite("focal_mm", &ImageMetadata::focal_mm)
      .def_readwrite("focal_35mm", &ImageMetadata::focal_35mm)
      .def_readwrite("sensor_width_mm", &ImageMetadata::sensor_width_mm)
      .def_readwrite("attitude_deg", &ImageMetadata::attitude_deg);
  MakeDataclass(metadata);
  m.def(
      "set_progress_sink",
      [](py::object sink) {
        if (sink.is_none()) {
          SetProgressSink({});
          return;
        }
        // The callable outlives this call in reporters on other threads: held, called and
        // released under the GIL.
        std::shared_ptr<py::object> held(new py::object(std::move(sink)), [](py::object* object) {
          py::gil_scoped_acquire gil;
          delete object;
        });
        SetProgressSink([held](const ProgressUpdate& update) {
          py::gil_scoped_acquire gil;
          try {
            (*held)(update.reporter, update.label, update.done, update.total, update.seconds, update.finished);
          } catch (py::error_already_set& error) {
            throw std::runtime_error(error.what());  // reported by the reporter as a warning
          }
        });
      },
      py::arg("sink"),
      "Calls sink(reporter, label, done, total, seconds, finished) for every progress reporter of the "
      "library (features, graph verification, infer, merge, render), from the threads that do the "
      "work, at most every 0.1 s per reporter plus its first and last update; None removes it. "
      "g3ar.progress.bars() draws tqdm bars with it.");
  m.def(
      "write_file_atomically",
      [](const std::filesystem::path& path, const py::bytes& data) {
        std::string bytes = data;
        py::gil_scoped_release release;
        WriteFileAtomically(path, bytes);
      },
      py::arg("path"), py::arg("data"),
      "Writes bytes to path through g3ar's atomic writer (a temporary file beside it, fsync, rename): "
      "a reader sees the old file or the whole new one; raises RuntimeError, saying 'disk full' "
      "when it is, and leaves the old file when the write fails.");
  m.def("read_image_metadata", &ReadImageMetadata, py::arg("path"),
        "EXIF/XMP of an image file; raises RuntimeError when it cannot be read.");
  py::enum_<FocalSource> source(m, "FocalSource");
  source.value("pixels", FocalSource::kPixels)
      .value("sensor_width", FocalSource::kSensorWidth)
      .value("equivalent_35mm", FocalSource::kEquivalent35mm)
      .value("default", FocalSource::kDefault);
  m.attr("DEFAULT_FOCAL_FACTOR") = kDefaultFocalFactor;
  m.def(
      "camera_from_prior",
      [](const IntrinsicsPrior& prior, int width, int height, double factor) {
        FocalSource used = FocalSource::kDefault;
        Camera camera = CameraFromPrior(prior, width, height, factor, &used);
        return py::make_tuple(camera, used);
      },
      py::arg("prior"), py::arg("width"), py::arg("height"), py::arg("default_focal_factor") = kDefaultFocalFactor,
      "(camera, focal source): the initial camera of a width x height image from its prior.");
}

void BindReconstruction(py::module_& m) {
  py::class_<RegisteredImage> image(m, "RegisteredImage");
  image.def(py::init<>())
      .def_readwrite("image_id", &RegisteredImage::image_id)
      .def_readwrite("camera", &RegisteredImage::camera)
      .def_readwrite("cam_from_world", &RegisteredImage::cam_from_world)
      .def_readwrite("source_chunk", &RegisteredImage::source_chunk)
      .def_readwrite("component", &RegisteredImage::component)
      .def("projection_center", &RegisteredImage::ProjectionCenter);
  MakeDataclass(image);
  py::class_<ReconstructionComponent> component(m, "ReconstructionComponent");
  component.def(py::init<>())
      .def_readwrite("reference_chunk", &ReconstructionComponent::reference_chunk)
      .def_readwrite("chunks", &ReconstructionComponent::chunks)
      .def_readwrite("num_images", &ReconstructionComponent::num_images);
  MakeDataclass(component);
  py::class_<PointObservation> observation(m, "PointObservation");
  observation.def(py::init<>())
      .def_readwrite("image_id", &PointObservation::image_id)
      .def_readwrite("keypoint", &PointObservation::keypoint)
      .def_readwrite("pixel", &PointObservation::pixel);
  MakeDataclass(observation);
  py::class_<SparsePoint> sparse(m, "SparsePoint");
  sparse.def(py::init<>())
      .def_readwrite("position", &SparsePoint::position)
      .def_readwrite("color", &SparsePoint::color)
      .def_readwrite("error_px", &SparsePoint::error_px)
      .def_readwrite("component", &SparsePoint::component)
      .def_readwrite("track", &SparsePoint::track);
  MakeDataclass(sparse);
  py::class_<Reconstruction>(m, "Reconstruction",
                             "Registered cameras and merged points; frames are per component.")
      .def(py::init<>())
      .def_readwrite("images", &Reconstruction::images)
      .def_readwrite("components", &Reconstruction::components)
      .def_readwrite("points", &Reconstruction::points, "(N, 3) float32, world frame of each point's component")
      .def_readwrite("colors", &Reconstruction::colors, "(N, 3) uint8")
      .def_readwrite("point_confidence", &Reconstruction::point_confidence)
      .def_readwrite("point_image", &Reconstruction::point_image)
      .def_readwrite("point_component", &Reconstruction::point_component)
      .def_readwrite("sparse_points", &Reconstruction::sparse_points,
                     "points of the global refinement with their tracks (COLMAP's points3D)")
      .def_property_readonly("num_images", &Reconstruction::NumImages)
      .def_property_readonly("num_points", &Reconstruction::NumPoints)
      .def("find_image", &Reconstruction::FindImage, py::arg("image_id"),
           py::return_value_policy::reference_internal)
      .def("check", &Reconstruction::Check)
      .def("save", &Reconstruction::Save, py::arg("path"))
      .def_static("load", &Reconstruction::Load, py::arg("path"), "Reads a reconstruction.g3r file.")
      .def("projection_centers",
           [](const Reconstruction& r) {
             Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor> centers(r.images.size(), 3);
             for (size_t i = 0; i < r.images.size(); ++i) centers.row(i) = r.images[i].ProjectionCenter().transpose();
             return centers;
           },
           "(N, 3) camera centres in the order of images")
      .def("__repr__", [](const Reconstruction& r) {
        return "Reconstruction(num_images=" + std::to_string(r.NumImages()) +
               ", num_points=" + std::to_string(r.NumPoints()) +
               ", num_components=" + std::to_string(r.components.size()) + ")";
      });
}

void BindLogging(py::module_& m) {
  py::enum_<LogLevel> level(m, "LogLevel");
  level.value("debug", LogLevel::kDebug)
      .value("info", LogLevel::kInfo)
      .value("warning", LogLevel::kWarning)
      .value("error", LogLevel::kError)
      .value("off", LogLevel::kOff);
  AcceptStringNames(level, &LogLevelFromName, &LogLevelName);
  m.def("set_log_level", &SetLogLevel, py::arg("level"));
  m.def("get_log_level", &GetLogLevel);
  // Messages go to Python's logging (logger "g3ar"), so notebooks and scripts control them.
  m.def("_route_logs_to_python", []() {
    SetLogSink([](LogLevel level, const std::string& message) {
      py::gil_scoped_acquire gil;
      static const int kPythonLevels[] = {10, 20, 30, 40, 50};
      py::module_::import("logging").attr("getLogger")("g3ar").attr("log")(
          kPythonLevels[static_cast<int>(level)], message);
    });
  });
  m.def("_route_logs_to_stderr", []() { SetLogSink({}); });
}

}  // namespace

void BindCore(py::module_& m) {
  BindTransforms(m);
  BindCamera(m);
  BindImageCollection(m);
  BindImageMetadata(m);
  BindReconstruction(m);
  BindLogging(m);
}

}  // namespace g3ar::bindings
