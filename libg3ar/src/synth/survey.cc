#include "g3ar/synth/survey.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <functional>
#include <numeric>
#include <unordered_map>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "g3ar/core/atomic_file.h"
#include "g3ar/core/error.h"
#include "g3ar/core/logging.h"
#include "g3ar/core/progress.h"
#include "g3ar/core/threading.h"
#include "g3ar/io/colmap_text.h"
#include "g3ar/io/ply.h"
#include "g3ar/core/random.h"

namespace g3ar {
namespace fs = std::filesystem;

namespace {

// Which ground a camera sees: a grid over the scene and its margin (cells of the terrain's
// resolution), a cell seen when its centre on the terrain lies in front of a camera and inside
// its image (occlusion ignored), and one cell around each seen one added. The ground truth
// samples the margin's triangles whose centroid falls in a seen cell, so that what the outer
// lines' nadir footprints and the oblique views show beyond the surveyed area has a surface to
// be compared with (without it, points there counted as metres off).
class SeenGround {
 public:
  SeenGround(const Scene& scene, const Camera& camera, const std::vector<SurveyImage>& images) {
    const SceneOptions& options = scene.options();
    cell_ = options.terrain_resolution;
    x0_ = -0.5 * options.size_x - options.margin;
    y0_ = -0.5 * options.size_y - options.margin;
    nx_ = static_cast<int>(std::ceil((options.size_x + 2 * options.margin) / cell_));
    ny_ = static_cast<int>(std::ceil((options.size_y + 2 * options.margin) / cell_));
    std::vector<uint8_t> seen(static_cast<size_t>(nx_) * ny_, 0);
    ParallelFor(static_cast<size_t>(ny_), -1, [&](size_t row) {
      for (int i = 0; i < nx_; ++i) {
        const double x = x0_ + (i + 0.5) * cell_, y = y0_ + (static_cast<double>(row) + 0.5) * cell_;
        const Eigen::Vector3d ground(x, y, scene.TerrainHeight(x, y));
        for (const SurveyImage& image : images) {
          const Eigen::Vector3d in_camera = image.cam_from_world * ground;
          if (in_camera.z() <= 0) continue;
          const Eigen::Vector2d pixel = camera.ImgFromCam(in_camera);
          if (pixel.x() >= -0.5 && pixel.y() >= -0.5 && pixel.x() < camera.width - 0.5 &&
              pixel.y() < camera.height - 0.5) {
            seen[row * nx_ + i] = 1;
            break;
          }
        }
      }
    });
    seen_.assign(seen.size(), 0);
    for (int j = 0; j < ny_; ++j) {
      for (int i = 0; i < nx_; ++i) {
        if (!seen[static_cast<size_t>(j) * nx_ + i]) continue;
        for (int dj = -1; dj <= 1; ++dj) {
          for (int di = -1; di <= 1; ++di) {
            const int a = i + di, b = j + dj;
            if (a >= 0 && b >= 0 && a < nx_ && b < ny_) seen_[static_cast<size_t>(b) * nx_ + a] = 1;
          }
        }
      }
    }
  }

  bool operator()(const Eigen::Vector3d& point) const {
    const auto i = static_cast<int>(std::floor((point.x() - x0_) / cell_));
    const auto j = static_cast<int>(std::floor((point.y() - y0_) / cell_));
    return i >= 0 && j >= 0 && i < nx_ && j < ny_ && seen_[static_cast<size_t>(j) * nx_ + i] != 0;
  }

 private:
  double cell_ = 1, x0_ = 0, y0_ = 0;
  int nx_ = 0, ny_ = 0;
  std::vector<uint8_t> seen_;
};

FlightSpec Lawnmower(const std::string& name, double heading, double altitude, double half_x,
                     double half_y, double front, double side) {
  FlightSpec spec;
  spec.name = name;
  spec.pattern = FlightPattern::kLawnmower;
  spec.strip_heading_deg = heading;
  spec.altitude = altitude;
  spec.half_extent = {half_x, half_y};
  spec.front_overlap = front;
  spec.side_overlap = side;
  return spec;
}

FlightSpec Oblique(const std::string& name, double pitch, int headings, double altitude,
                   double half_x, double half_y, double overlap) {
  FlightSpec spec;
  spec.name = name;
  spec.pattern = FlightPattern::kOblique;
  spec.pitch_deg = pitch;
  spec.num_headings = headings;
  spec.altitude = altitude;
  spec.half_extent = {half_x, half_y};
  spec.front_overlap = spec.side_overlap = overlap;
  return spec;
}

FlightSpec Orbit(const std::string& name, double radius, double altitude, double pitch, int images) {
  FlightSpec spec;
  spec.name = name;
  spec.pattern = FlightPattern::kOrbit;
  spec.orbit_radius = radius;
  spec.altitude = altitude;
  spec.pitch_deg = pitch;
  spec.orbit_images = images;
  return spec;
}

// Writes a float32 (H, W) array as a NumPy .npy file.
void WriteNpy(const fs::path& path, const FloatRaster& raster) {
  std::string header = fmt::format("{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {}), }}",
                                   raster.rows(), raster.cols());
  const size_t total = 10 + header.size() + 1;
  header += std::string((64 - total % 64) % 64, ' ') + "\n";
  AtomicFileWriter file(path);
  std::ostream& out = file.stream();
  out.write("\x93NUMPY\x01\x00", 8);
  const uint16_t length = static_cast<uint16_t>(header.size());
  out.write(reinterpret_cast<const char*>(&length), 2);
  out << header;
  out.write(reinterpret_cast<const char*>(raster.data()), static_cast<std::streamsize>(raster.size() * 4));
  file.Commit();
}

}  // namespace

std::vector<std::string> SurveyOptions::PresetNames() { return {"tiny", "small", "city", "large", "xlarge"}; }

SurveyOptions SurveyOptions::Preset(const std::string& name, uint64_t seed) {
  SurveyOptions options;
  options.preset = name;
  options.seed = seed;
  options.scene.seed = seed;
  if (name == "tiny") {
    options.scene.size_x = 240;
    options.scene.size_y = 200;
    options.scene.margin = 150;
    options.image_width = 640;
    options.image_height = 480;
    options.flights = {Lawnmower("nadir", 0, 60, 60, 50, 0.7, 0.6),
                       Oblique("oblique", 35, 2, 60, 60, 50, 0.6)};
  } else if (name == "small") {
    options.scene.size_x = options.scene.size_y = 400;
    options.flights = {Lawnmower("nadir_ns", 0, 80, 170, 170, 0.7, 0.65),
                       Lawnmower("nadir_ew", 90, 90, 170, 170, 0.7, 0.65),
                       Oblique("oblique", 40, 4, 80, 170, 170, 0.45)};
  } else if (name == "city") {
    options.scene.size_x = options.scene.size_y = 800;
    options.scene.margin = 300;
    options.flights = {Lawnmower("nadir_ns", 0, 100, 370, 370, 0.75, 0.7),
                       Lawnmower("nadir_ew", 90, 110, 370, 370, 0.75, 0.7),
                       Oblique("oblique_40", 40, 4, 100, 370, 370, 0.6),
                       Lawnmower("revisit_high", 0, 170, 300, 300, 0.75, 0.65),
                       Orbit("orbit", 260, 130, 45, 200)};
  } else if (name == "large") {
    options.scene.size_x = options.scene.size_y = 1400;
    options.scene.margin = 350;
    options.scene.terrain_resolution = 7;
    options.flights = {Lawnmower("nadir_ns", 0, 110, 670, 670, 0.72, 0.67),
                       Lawnmower("nadir_ew", 90, 120, 670, 670, 0.72, 0.67),
                       Oblique("oblique_40", 40, 4, 110, 670, 670, 0.6),
                       Oblique("oblique_30", 30, 4, 140, 600, 600, 0.6),
                       Lawnmower("revisit_high", 45, 180, 600, 600, 0.72, 0.62),
                       Orbit("orbit", 420, 150, 45, 500)};
  } else if (name == "xlarge") {
    // `large` over 1.84x the area (about 10,000 images): the scale benchmark's survey.
    options.scene.size_x = options.scene.size_y = 1900;
    options.scene.margin = 400;
    options.scene.terrain_resolution = 7;
    options.flights = {Lawnmower("nadir_ns", 0, 110, 910, 910, 0.72, 0.67),
                       Lawnmower("nadir_ew", 90, 120, 910, 910, 0.72, 0.67),
                       Oblique("oblique_40", 40, 4, 110, 910, 910, 0.6),
                       Oblique("oblique_30", 30, 4, 140, 815, 815, 0.6),
                       Lawnmower("revisit_high", 45, 180, 815, 815, 0.72, 0.62),
                       Orbit("orbit", 570, 150, 45, 680)};
  } else {
    G3AR_THROW_ARG("unknown survey preset '{}' (tiny | small | city | large | xlarge)", name);
  }
  SeededRandom rng(seed);
  double start = 1.7e9 + std::floor(rng.Uniform(0, 3e7));
  for (FlightSpec& flight : options.flights) {
    flight.start_time = start;
    start += 3600.0 + std::floor(rng.Uniform(0, 7200));  // flights hours apart
  }
  return options;
}

void SurveyOptions::Check() const {
  scene.Check();
  render.Check();
  G3AR_CHECK_ARG(image_width >= 16 && image_height >= 16, "image size {}x{} too small", image_width,
                 image_height);
  G3AR_CHECK_ARG(!flights.empty(), "a survey needs at least one flight");
  std::vector<std::string> names;
  for (const FlightSpec& flight : flights) {
    flight.Check();
    G3AR_CHECK_ARG(flight.name.find_first_of("/\\ ") == std::string::npos,
                   "flight name '{}' must not contain slashes or spaces", flight.name);
    G3AR_CHECK_ARG(std::find(names.begin(), names.end(), flight.name) == names.end(),
                   "flight name '{}' is used twice", flight.name);
    names.push_back(flight.name);
  }
}

void DatasetWriteOptions::Check() const {
  G3AR_CHECK_ARG(jpeg_quality >= 1 && jpeg_quality <= 100, "jpeg_quality must be 1..100");
  G3AR_CHECK_ARG(point_spacing > 0.05, "point_spacing must exceed 0.05 m, got {}", point_spacing);
}

namespace {

// Roll, pitch and yaw (degrees) of a camera as a gimbal records them (SurveyImage::attitude_deg),
// ENU world (x east, y north, z up); yaw off by yaw_error.
Eigen::Vector3d RecordedAttitude(const Rigid3d& cam_from_world, double yaw_error) {
  const Eigen::Matrix3d world_from_cam = cam_from_world.rotation.conjugate().toRotationMatrix();
  const Eigen::Vector3d axis = world_from_cam.col(2), top = -world_from_cam.col(1);
  // The way the camera faces: the image's top edge for a nadir view, the optical axis for a
  // level one; their sum is horizontal-nonzero for every tilt.
  const Eigen::Vector3d facing = axis + top;
  const double yaw = std::atan2(facing.x(), facing.y()) * 180.0 / M_PI + yaw_error;
  const double pitch = std::asin(std::clamp(axis.z(), -1.0, 1.0)) * 180.0 / M_PI;
  return {0.0, pitch, std::fmod(std::fmod(yaw, 360.0) + 360.0, 360.0)};
}

}  // namespace

SyntheticSurvey SyntheticSurvey::Make(const SurveyOptions& options) {
  options.Check();
  SyntheticSurvey survey;
  survey.options_ = options;
  survey.scene_ = Scene::Generate(options.scene);
  survey.camera_ = Camera::FromFieldOfView(options.image_width, options.image_height,
                                           options.horizontal_fov_deg);
  survey.camera_.camera_id = 0;
  survey.enu_ = EnuFrame(options.enu_origin);
  SeededRandom rng(options.seed * 1000003 + 17);
  SeededRandom heading_rng(options.seed * 1000003 + 29);  // its own stream: the GPS draws stay as they were
  for (uint32_t f = 0; f < options.flights.size(); ++f) {
    const FlightSpec& spec = options.flights[f];
    const std::vector<PlannedView> views = PlanFlight(spec, survey.camera_);
    std::vector<size_t> label(views.size());
    std::iota(label.begin(), label.end(), 0);
    if (spec.frame_order != FrameOrder::kKept) {
      for (size_t k = label.size(); k > 1; --k) std::swap(label[k - 1], label[rng.Index(k)]);
    }
    for (size_t k = 0; k < views.size(); ++k) {
      SurveyImage image;
      image.flight = f;
      image.plan_index = static_cast<int>(k);
      image.cam_from_world = views[k].cam_from_world;
      switch (spec.frame_order) {
        case FrameOrder::kKept:
          image.name = fmt::format("{}/{:05d}.jpg", spec.name, k);
          image.frame = static_cast<int>(k);
          image.timestamp = views[k].timestamp;
          break;
        case FrameOrder::kShuffled:
          image.name = fmt::format("{}/{:05d}.jpg", spec.name, label[k]);
          image.frame = static_cast<int>(label[k]);
          break;
        case FrameOrder::kDropped:
          image.name = fmt::format("{}/img_{:016x}.jpg", spec.name, rng.Next());
          break;
      }
      const Eigen::Vector3d center = image.cam_from_world.Inverse().translation;
      const Eigen::Vector3d noisy =
          center + Eigen::Vector3d(spec.gps_noise_horizontal * rng.Normal(),
                                   spec.gps_noise_horizontal * rng.Normal(),
                                   spec.gps_noise_vertical * rng.Normal());
      const Eigen::Vector3d geodetic = survey.enu_.GeodeticFromEnu(noisy);
      image.gps = {geodetic[0], geodetic[1], geodetic[2]};
      image.attitude_deg = RecordedAttitude(image.cam_from_world, spec.heading_noise_deg * heading_rng.Normal());
      survey.images_.push_back(std::move(image));
    }
  }
  return survey;
}

std::optional<size_t> SyntheticSurvey::FindImage(const std::string& name) const {
  for (size_t k = 0; k < images_.size(); ++k) {
    if (images_[k].name == name) return k;
  }
  return std::nullopt;
}

RenderedView SyntheticSurvey::Render(size_t index, const RenderOptions& options) const {
  G3AR_CHECK_ARG(index < images_.size(), "survey image {} out of range ({})", index, images_.size());
  return RenderView(scene_, camera_, images_[index].cam_from_world, options);
}

ImageCollection SyntheticSurvey::Collection(const fs::path& images_root) const {
  std::vector<ImageInfo> infos;
  const Camera colmap = camera_.WithConvention(PixelConvention::kHalfCenters);
  for (const SurveyImage& image : images_) {
    ImageInfo info;
    info.name = image.name;
    info.sequence_id = image.flight;
    info.has_frame = image.frame.has_value();
    info.frame = image.frame.value_or(image.plan_index);
    info.timestamp = image.timestamp;
    info.gps = image.gps;
    info.attitude_deg = image.attitude_deg;
    info.intrinsics.fx = colmap.fx;
    info.intrinsics.fy = colmap.fy;
    info.intrinsics.cx = colmap.cx;
    info.intrinsics.cy = colmap.cy;
    infos.push_back(std::move(info));
  }
  std::vector<std::string> names;
  for (const FlightSpec& flight : options_.flights) names.push_back(flight.name);
  return ImageCollection::FromImages(std::move(infos), std::move(names), images_root);
}

std::vector<RegisteredImage> SyntheticSurvey::GroundTruth(const ImageCollection& collection) const {
  std::unordered_map<std::string, size_t> by_name;
  for (size_t k = 0; k < images_.size(); ++k) by_name.emplace(images_[k].name, k);
  std::vector<RegisteredImage> truth;
  for (const ImageInfo& info : collection.images()) {
    const auto it = by_name.find(info.name);
    G3AR_CHECK_ARG(it != by_name.end(), "image '{}' is not part of this survey", info.name);
    RegisteredImage image;
    image.image_id = info.image_id;
    image.camera = camera_;
    image.cam_from_world = images_[it->second].cam_from_world;
    truth.push_back(image);
  }
  return truth;
}

size_t SyntheticSurvey::WriteDataset(const fs::path& root, const DatasetWriteOptions& options) const {
  options.Check();
  const fs::path images_root = root / "images";
  const fs::path gt = root / "gt";
  fs::create_directories(images_root);
  fs::create_directories(gt);
  for (const FlightSpec& flight : options_.flights) {
    fs::create_directories(images_root / flight.name);
    if (options.depth_maps) fs::create_directories(gt / "depth" / flight.name);
  }
  const ImageCollection collection = Collection(images_root);
  collection.WriteManifest(root / "metadata.csv");

  // Ground truth: COLMAP text model (ids follow the manifest's image ids), points, description.
  std::vector<ColmapImage> colmap_images;
  for (const ImageInfo& info : collection.images()) {
    ColmapImage image;
    image.image_id = info.image_id;
    image.camera_id = 0;
    image.name = info.name;
    image.cam_from_world = images_[*FindImage(info.name)].cam_from_world;
    colmap_images.push_back(std::move(image));
  }
  WriteColmapTextModel(gt, {camera_}, colmap_images);
  {
    std::vector<Eigen::Vector3d> points;
    std::vector<Eigen::Vector3f> colors;
    const SeenGround seen(scene_, camera_, images_);
    scene_.SamplePoints(options.point_spacing, &points, &colors, std::cref(seen));
    PointCloud cloud;
    cloud.points.reserve(points.size());
    for (size_t k = 0; k < points.size(); ++k) {
      cloud.points.push_back(points[k].cast<float>());
      cloud.colors.push_back((colors[k] * 255.0f).array().round().cast<uint8_t>());
    }
    WritePly(gt / "points.ply", cloud);
  }
  {
    nlohmann::ordered_json json;
    json["generator"] = "g3ar synth";
    json["preset"] = options_.preset;
    json["seed"] = options_.seed;
    json["ground_truth_version"] = kGroundTruthVersion;
    json["enu_origin"] = {{"lat", options_.enu_origin[0]}, {"lon", options_.enu_origin[1]},
                          {"alt", options_.enu_origin[2]}};
    json["frame"] = "local ENU metres (x east, y north, z up) at enu_origin";
    json["camera"] = {{"width", camera_.width}, {"height", camera_.height},
                      {"horizontal_fov_deg", options_.horizontal_fov_deg}};
    json["scene"] = {{"size_x", options_.scene.size_x}, {"size_y", options_.scene.size_y},
                     {"triangles", scene_.triangles().size()}};
    nlohmann::ordered_json flights = nlohmann::ordered_json::array();
    for (uint32_t f = 0; f < options_.flights.size(); ++f) {
      const FlightSpec& spec = options_.flights[f];
      const size_t count = std::count_if(images_.begin(), images_.end(),
                                         [&](const SurveyImage& i) { return i.flight == f; });
      nlohmann::ordered_json entry = {{"name", spec.name}, {"pattern", FlightPatternName(spec.pattern)},
                                      {"altitude", spec.altitude}};
      if (spec.pattern != FlightPattern::kLawnmower) entry["pitch_deg"] = spec.pitch_deg;
      entry["frame_order"] = FrameOrderName(spec.frame_order);
      entry["gps_noise_horizontal"] = spec.gps_noise_horizontal;
      entry["heading_noise_deg"] = spec.heading_noise_deg;
      entry["gps_noise_vertical"] = spec.gps_noise_vertical;
      entry["images"] = count;
      flights.push_back(entry);
    }
    json["flights"] = flights;
    WriteFileAtomically(gt / "survey.json", json.dump(2) + "\n");
  }

  ProgressReporter progress("render", images_.size());
  ParallelFor(images_.size(), options.num_threads, [&](size_t k) {
    const RenderedView view = Render(k);
    WriteImage(view, images_root / images_[k].name, options.jpeg_quality);
    if (options.depth_maps) {
      fs::path depth_path = gt / "depth" / images_[k].name;
      depth_path.replace_extension(".npy");
      WriteNpy(depth_path, view.depth);
    }
    progress.Advance();
  });
  progress.Finish();
  LogInfo("wrote {} images of {} flights to {}", images_.size(), options_.flights.size(), root.string());
  return images_.size();
}

}  // namespace g3ar
