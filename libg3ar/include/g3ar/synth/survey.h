// A synthetic multi-flight aerial survey with exact ground truth: a city scene, several flights
// over it (nadir strips, cross-strips, obliques, orbits, revisits), per-image GPS with noise
// (WGS84 from a local ENU origin), timestamps and intrinsics; rendered into a dataset folder:
//   DATASET/images/<flight>/<frame>.jpg, DATASET/metadata.csv,
//   DATASET/gt/{cameras,images,points3D}.txt (COLMAP text), gt/points.ply, gt/survey.json,
//   optionally gt/depth/<flight>/<frame>.npy (float32 depth along the optical axis, 0 = sky).
// Presets: tiny (~60 images, 2 flights), small (~400, 3), city (~2,000, 5 with obliques),
// large (~5,600, the size of MatrixCity Small City).
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "g3ar/core/camera.h"
#include "g3ar/core/geodesy.h"
#include "g3ar/core/image_collection.h"
#include "g3ar/core/reconstruction.h"
#include "g3ar/synth/flight_plan.h"
#include "g3ar/synth/renderer.h"
#include "g3ar/synth/scene.h"

namespace g3ar {

struct SurveyOptions {
  // Recorded in gt/survey.json with `seed`: the simulated backbone rebuilds the survey from them.
  std::string preset = "custom";
  SceneOptions scene;  // the synthetic city flown over
  int image_width = 768, image_height = 576;  // pixels of every image
  double horizontal_fov_deg = 70.0;  // degrees, of the one pinhole camera of all flights
  std::vector<FlightSpec> flights;  // flown in order, one image sequence each
  Eigen::Vector3d enu_origin = Eigen::Vector3d(47.3769, 8.5417, 408.0);  // lat, lon, alt
  RenderOptions render;  // how the views are rendered
  uint64_t seed = 0;  // frame shuffles, hashed file names and GPS noise (scene.seed: the scene)

  // tiny | small | city | large | xlarge, with every random choice derived from `seed`.
  static SurveyOptions Preset(const std::string& name, uint64_t seed = 0);
  static std::vector<std::string> PresetNames();
  void Check() const;
};

struct SurveyImage {
  std::string name;           // path relative to images/
  uint32_t flight = 0;
  int plan_index = 0;         // position in the flight as flown
  std::optional<int> frame;   // as written to the manifest (absent when the order is dropped)
  std::optional<double> timestamp;
  Rigid3d cam_from_world;     // ground truth
  GpsPosition gps;            // with the flight's GPS noise
  // As a DJI gimbal records it: roll 0, pitch of the optical axis (-90 looking straight down),
  // yaw the compass heading (clockwise from north) the image's top edge faces, with the flight's
  // heading noise.
  Eigen::Vector3d attitude_deg = Eigen::Vector3d::Zero();
};

// What gt/ of a dataset holds, recorded in gt/survey.json as "ground_truth_version": 2 since
// gt/points.ply also covers the margin the cameras see (a dataset without the field has 1).
constexpr int kGroundTruthVersion = 2;

struct DatasetWriteOptions {
  bool depth_maps = false;     // also write each view's depth to gt/depth/ (.npy)
  int jpeg_quality = 92;       // of the written images, 1..100
  double point_spacing = 1.0;  // metres between ground-truth surface samples
  int num_threads = -1;        // rendering threads (<= 0: all cores)
  void Check() const;
};

class SyntheticSurvey {
 public:
  // Builds the scene and flies the plans (no rendering yet).
  static SyntheticSurvey Make(const SurveyOptions& options);

  const SurveyOptions& options() const { return options_; }
  const Scene& scene() const { return scene_; }
  const Camera& camera() const { return camera_; }
  const std::vector<SurveyImage>& images() const { return images_; }
  const EnuFrame& enu() const { return enu_; }
  std::optional<size_t> FindImage(const std::string& name) const;

  RenderedView Render(size_t index, const RenderOptions& options) const;
  RenderedView Render(size_t index) const { return Render(index, options_.render); }

  // The images as an ImageCollection (the manifest the dataset's metadata.csv holds).
  ImageCollection Collection(const std::filesystem::path& images_root = {}) const;
  // True camera and pose of each image of `collection` (matched by name), keyed by its ids.
  std::vector<RegisteredImage> GroundTruth(const ImageCollection& collection) const;

  // Renders every image and writes the dataset folder; returns the number of images written.
  size_t WriteDataset(const std::filesystem::path& root, const DatasetWriteOptions& options = {}) const;

 private:
  SurveyOptions options_;
  Scene scene_;
  Camera camera_;
  EnuFrame enu_{Eigen::Vector3d(0, 0, 0)};
  std::vector<SurveyImage> images_;
};

}  // namespace g3ar
