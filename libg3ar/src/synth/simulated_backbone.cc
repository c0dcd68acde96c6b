#include "g3ar/synth/simulated_backbone.h"

#include <algorithm>
#include <cmath>
#include <filesystem>

#include <nlohmann/json.hpp>

#include "g3ar/backbone/backbone_registry.h"
#include "g3ar/core/binary_io.h"
#include "g3ar/core/error.h"
#include "g3ar/core/random.h"

namespace g3ar {
SimulatedBackboneOptions SimulatedBackboneOptions::Preset(const std::string& name) {
  SimulatedBackboneOptions options;
  options.name = "simulated-" + name;
  if (name == "exact") {
    options.rotation_noise_deg = options.translation_noise = options.depth_noise = 0;
    options.depth_outlier_fraction = 0;
    options.edge_bleeding_px = 0;
  } else if (name == "vggt") {
    options.rotation_noise_deg = 0.5;
    options.translation_noise = 0.012;
    options.depth_noise = 0.04;
    options.depth_outlier_fraction = 0.05;
    options.edge_bleeding_px = 3;
    options.focal_error = 0.03;
  } else if (name == "pi3") {
    options.rotation_noise_deg = 0.2;
    options.translation_noise = 0.005;
    options.depth_noise = 0.02;
    options.depth_outlier_fraction = 0.02;
    options.edge_bleeding_px = 2;
    options.focal_error = 0.015;
    options.model_width = 518;
    options.model_height = 378;
  } else if (name == "da3") {
    options.rotation_noise_deg = 0.17;
    options.translation_noise = 0.0045;
    options.depth_noise = 0.016;
    options.depth_outlier_fraction = 0.02;
    options.edge_bleeding_px = 2;
    options.focal_error = 0.01;
    options.model_width = 504;
    options.model_height = 378;
  } else {
    G3AR_THROW_ARG("unknown simulated backbone preset '{}' (exact | vggt | pi3 | da3)", name);
  }
  return options;
}

void SimulatedBackboneOptions::Check() const {
  G3AR_CHECK_ARG(model_width >= 8 && model_height >= 8, "model resolution {}x{} too small",
                 model_width, model_height);
  G3AR_CHECK_ARG(rotation_noise_deg >= 0 && translation_noise >= 0 && depth_noise >= 0 &&
                     focal_error >= 0 && edge_bleeding_px >= 0,
                 "simulated backbone noise levels must be >= 0");
  G3AR_CHECK_ARG(depth_outlier_fraction >= 0 && depth_outlier_fraction < 1,
                 "depth_outlier_fraction must be in [0, 1)");
  G3AR_CHECK_ARG(max_chunk_scale >= 1, "max_chunk_scale must be >= 1");
}

SimulatedBackbone::SimulatedBackbone(std::shared_ptr<const SyntheticSurvey> survey,
                                     SimulatedBackboneOptions options)
    : survey_(std::move(survey)), options_(std::move(options)) {
  G3AR_CHECK_ARG(survey_ != nullptr, "SimulatedBackbone needs a survey");
  options_.Check();
}

std::map<chunk_t, Sim3d> SimulatedBackbone::ChunkFrames() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return chunk_frames_;
}

ChunkPrediction SimulatedBackbone::Predict(const ImageCollection& images, const Chunk& chunk) {
  chunk.Check();
  SeededRandom rng(options_.seed * 0x9E3779B97F4A7C15ull + chunk.chunk_id * 7919 + 1);
  std::vector<size_t> survey_index;
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (image_t image_id : chunk.members) {
    const std::string& name = images.Image(image_id).name;
    const auto index = survey_->FindImage(name);
    G3AR_CHECK_ARG(index.has_value(), "SimulatedBackbone: image '{}' is not in the survey", name);
    survey_index.push_back(*index);
    centroid += survey_->images()[*index].cam_from_world.Inverse().translation;
  }
  centroid /= static_cast<double>(survey_index.size());
  double extent = 0;
  for (size_t index : survey_index) {
    extent += (survey_->images()[index].cam_from_world.Inverse().translation - centroid).squaredNorm();
  }
  extent = std::max(1.0, std::sqrt(extent / survey_index.size()));

  const double scale = std::exp(std::log(options_.max_chunk_scale) * rng.Uniform(-1.0, 1.0));
  const Sim3d chunk_from_world =
      Sim3d(scale, RandomRotation(rng), extent * Eigen::Vector3d(rng.Normal(), rng.Normal(), rng.Normal())) *
      Sim3d(1.0, Eigen::Quaterniond::Identity(), -centroid);
  const double focal_factor = 1.0 + options_.focal_error * rng.Normal();

  // Model resolution: scale the image to the model width; pad or crop rows, centred.
  const Camera& camera = survey_->camera();
  const double s = static_cast<double>(camera.width) / options_.model_width;
  const int W = options_.model_width, H = options_.model_height;
  ModelToOriginal to_original;
  to_original.scale_x = to_original.scale_y = s;
  to_original.offset_x = 0.5 * (s - 1.0);
  to_original.offset_y = 0.5 * (s - 1.0) + 0.5 * (camera.height - s * H);
  to_original.original_width = camera.width;
  to_original.original_height = camera.height;
  // The true camera at model resolution: original pixel = s * model pixel + offset.
  Camera model_camera = camera.WithConvention(PixelConvention::kIntegerCenters);
  model_camera.fx /= s;
  model_camera.fy /= s;
  model_camera.cx = (model_camera.cx - to_original.offset_x) / s;
  model_camera.cy = (model_camera.cy - to_original.offset_y) / s;
  model_camera.width = W;
  model_camera.height = H;

  ChunkPrediction prediction;
  prediction.chunk_id = chunk.chunk_id;
  prediction.backbone = options_.name;
  prediction.width = W;
  prediction.height = H;
  prediction.scale_kind = ScaleKind::kRelative;
  prediction.confidence_kind = ConfidenceKind::kExpPlusOne;
  RenderOptions render;
  render.render_color = options_.colors;
  render.supersampling = 1;
  for (size_t m = 0; m < survey_index.size(); ++m) {
    const SurveyImage& truth = survey_->images()[survey_index[m]];
    const RenderedView view = RenderView(survey_->scene(), model_camera, truth.cam_from_world, render);
    ImagePrediction image;
    image.image_id = chunk.members[m];
    // Pose in the chunk frame, with noise on the rotation and the centre.
    const Rigid3d world_from_cam = truth.cam_from_world.Inverse();
    const Rigid3d noisy_world_from_cam(
        SmallRotation(rng, options_.rotation_noise_deg) * world_from_cam.rotation,
        world_from_cam.translation + options_.translation_noise * extent *
                                         Eigen::Vector3d(rng.Normal(), rng.Normal(), rng.Normal()));
    image.cam_from_chunk = chunk_from_world.TransformCameraPose(noisy_world_from_cam.Inverse());
    image.K = model_camera.K();
    image.K(0, 0) *= focal_factor;
    image.K(1, 1) *= focal_factor;
    image.to_original = to_original;

    image.depth.resize(H, W);
    image.confidence.resize(H, W);
    image.confidence_normalized.resize(H, W);
    image.valid.resize(H, W);
    // Edge bleeding: pixels near a depth discontinuity blend the two sides.
    const FloatRaster& z = view.depth;
    MaskRaster near_edge = MaskRaster::Zero(H, W);
    if (options_.edge_bleeding_px > 0) {
      for (int v = 0; v < H; ++v) {
        for (int u = 0; u < W; ++u) {
          const float here = z(v, u);
          const bool edge = (u + 1 < W && (z(v, u + 1) <= 0) != (here <= 0)) ||
                            (v + 1 < H && (z(v + 1, u) <= 0) != (here <= 0)) ||
                            (u + 1 < W && here > 0 && std::abs(z(v, u + 1) - here) > 0.05f * here) ||
                            (v + 1 < H && here > 0 && std::abs(z(v + 1, u) - here) > 0.05f * here);
          if (!edge) continue;
          const int r = options_.edge_bleeding_px;
          for (int dv = -r; dv <= r; ++dv) {
            for (int du = -r; du <= r; ++du) {
              const int uu = u + du, vv = v + dv;
              if (uu >= 0 && vv >= 0 && uu < W && vv < H) near_edge(vv, uu) = 1;
            }
          }
        }
      }
    }
    for (int v = 0; v < H; ++v) {
      for (int u = 0; u < W; ++u) {
        const double true_depth = z(v, u);
        const Eigen::Vector2d original = to_original.Apply(Eigen::Vector2d(u, v));
        const bool inside = original.x() >= -0.5 && original.y() >= -0.5 &&
                            original.x() <= camera.width - 0.5 && original.y() <= camera.height - 0.5;
        if (true_depth <= 0 || !inside) {  // sky or padding: no prediction
          image.depth(v, u) = 0;
          image.confidence(v, u) = 1.0f;
          image.confidence_normalized(v, u) = 0;
          image.valid(v, u) = 0;
          continue;
        }
        double factor = 1.0 + options_.depth_noise * rng.Normal();
        bool outlier = false;
        if (options_.depth_outlier_fraction > 0 && rng.Uniform() < options_.depth_outlier_fraction) {
          factor = rng.Uniform(0.5, 1.5);
          outlier = true;
        }
        double depth = true_depth * factor;
        if (near_edge(v, u)) {
          // Blend with the farthest neighbour within the bleeding radius.
          double far = true_depth;
          const int r = options_.edge_bleeding_px;
          for (int dv = -r; dv <= r; ++dv) {
            for (int du = -r; du <= r; ++du) {
              const int uu = std::clamp(u + du, 0, W - 1), vv = std::clamp(v + dv, 0, H - 1);
              if (z(vv, uu) > 0) far = std::max(far, static_cast<double>(z(vv, uu)));
            }
          }
          depth = (1.0 - 0.5 * rng.Uniform()) * depth + 0.5 * rng.Uniform() * (far - depth);
        }
        depth = std::max(depth, 1e-3 * true_depth);
        const double relative_error = std::abs(depth / true_depth - 1.0);
        // Confidence falls with the error (as learned confidences do), with some noise.
        const double sigma = std::max(options_.depth_noise, 0.005);
        double confidence = std::exp(-relative_error / (2.0 * sigma)) * (0.85 + 0.15 * rng.Uniform());
        if (outlier) confidence *= 0.5;
        confidence = std::clamp(confidence, 0.0, 1.0);
        image.depth(v, u) = static_cast<float>(scale * depth);
        image.confidence(v, u) = static_cast<float>(1.0 + std::exp(6.0 * confidence - 2.0));
        image.confidence_normalized(v, u) = static_cast<float>(confidence);
        image.valid(v, u) = 1;
      }
    }
    if (options_.colors) {
      image.colors.resize(static_cast<Eigen::Index>(H) * W, 3);
      std::copy(view.rgb.begin(), view.rgb.end(), image.colors.data());
    }
    prediction.images.push_back(std::move(image));
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    chunk_frames_[chunk.chunk_id] = chunk_from_world;
  }
  CheckPredictionForChunk(prediction, chunk);
  return prediction;
}

namespace {

// The survey behind a synthetic dataset, from the preset and seed `g3ar synth` recorded in
// gt/survey.json; one per (preset, seed) while a backbone uses it.
std::shared_ptr<const SyntheticSurvey> SurveyOfDataset(const std::filesystem::path& dataset, const ImageCollection& images) {
  const std::filesystem::path path = dataset / "gt" / "survey.json";
  G3AR_CHECK_ARG(std::filesystem::exists(path), "backbone 'simulated' needs a synthetic dataset: {} is missing (make one with "
                                   "`g3ar synth`)", path.string());
  const nlohmann::json json = nlohmann::json::parse(ReadTextFile(path));
  const std::string preset = json.at("preset").get<std::string>();
  const uint64_t seed = json.at("seed").get<uint64_t>();
  static std::mutex mutex;
  static std::map<std::pair<std::string, uint64_t>, std::weak_ptr<const SyntheticSurvey>> cache;
  std::lock_guard<std::mutex> lock(mutex);
  std::shared_ptr<const SyntheticSurvey> survey = cache[{preset, seed}].lock();
  if (!survey) {
    survey = std::make_shared<const SyntheticSurvey>(SyntheticSurvey::Make(SurveyOptions::Preset(preset, seed)));
    cache[{preset, seed}] = survey;
  }
  for (const ImageInfo& image : images.images()) {
    G3AR_CHECK_ARG(survey->FindImage(image.name).has_value(),
                   "backbone 'simulated': image {} is not part of the '{}' survey (seed {}) that {} names", image.name,
                   preset, seed, path.string());
  }
  return survey;
}

std::unique_ptr<Backbone> MakeSimulated(const std::string& argument, const BackboneContext& context) {
  SimulatedBackboneOptions options = SimulatedBackboneOptions::Preset(argument.empty() ? "pi3" : argument);
  options.seed = context.options.simulated_seed;
  return std::make_unique<SimulatedBackbone>(SurveyOfDataset(context.dataset, context.images), options);
}

}  // namespace

void RegisterSimulatedBackbone() { RegisterBackbone("simulated", &MakeSimulated); }

}  // namespace g3ar
