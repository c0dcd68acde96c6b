#include "g3ar/synth/synthetic_chunks.h"

#include <algorithm>
#include <cmath>
#include <map>

#include "g3ar/core/error.h"
#include "g3ar/core/random.h"

namespace g3ar {
namespace {

// Nadir camera at `center` with the image x axis along `heading` (radians from world x).
Rigid3d NadirCamFromWorld(const Eigen::Vector3d& center, double heading) {
  Eigen::Matrix3d world_from_cam;
  world_from_cam.col(0) = Eigen::Vector3d(std::cos(heading), std::sin(heading), 0);
  world_from_cam.col(1) = Eigen::Vector3d(std::sin(heading), -std::cos(heading), 0);
  world_from_cam.col(2) = Eigen::Vector3d(0, 0, -1);
  return Rigid3d(Eigen::Quaterniond(world_from_cam), center).Inverse();
}

// Depth along the optical axis where a pixel's ray meets the terrain (fixed-point iteration).
double RayTerrainDepth(const Rigid3d& cam_from_world, const Camera& camera, double u, double v,
                       double amplitude) {
  const Rigid3d world_from_cam = cam_from_world.Inverse();
  const Eigen::Vector2d normalized = camera.CamFromImg(Eigen::Vector2d(u, v));
  const Eigen::Vector3d direction = world_from_cam.rotation * Eigen::Vector3d(normalized.x(), normalized.y(), 1.0);
  const Eigen::Vector3d origin = world_from_cam.translation;
  double t = (0.0 - origin.z()) / direction.z();
  for (int iteration = 0; iteration < 30; ++iteration) {
    const Eigen::Vector3d p = origin + t * direction;
    t = (SyntheticTerrainHeight(p.x(), p.y(), amplitude) - origin.z()) / direction.z();
  }
  return t;  // ray parameter with unit z in camera coordinates = depth
}

}  // namespace

double SyntheticTerrainHeight(double x, double y, double amplitude) {
  return amplitude * (std::sin(x / 37.0) * std::cos(y / 53.0) + 0.5 * std::sin((x + y) / 19.0));
}

void SyntheticChunksOptions::Check() const {
  G3AR_CHECK_ARG(num_flights >= 1 && strips_per_flight >= 1 && images_per_strip >= 2,
                 "synthetic survey needs >= 1 flight, >= 1 strip and >= 2 images per strip");
  G3AR_CHECK_ARG(chunk_core_size >= 3 && chunk_max_size >= chunk_core_size,
                 "synthetic chunks need 3 <= chunk_core_size <= chunk_max_size, got {} / {}",
                 chunk_core_size, chunk_max_size);
  G3AR_CHECK_ARG(model_width >= 4 && model_height >= 4, "model resolution too small");
  G3AR_CHECK_ARG(max_chunk_scale >= 1, "max_chunk_scale must be >= 1");
  G3AR_CHECK_ARG(depth_outlier_fraction >= 0 && depth_outlier_fraction < 1,
                 "depth_outlier_fraction must be in [0, 1)");
}

SyntheticChunks MakeSyntheticChunks(const SyntheticChunksOptions& options) {
  options.Check();
  SeededRandom rng(options.seed);
  SyntheticChunks scene;

  // Cameras: flights shifted by half a strip so their footprints interleave and overlap.
  const Camera camera = Camera::FromFieldOfView(options.image_width, options.image_height,
                                                options.horizontal_fov_deg);
  for (int flight = 0; flight < options.num_flights; ++flight) {
    const double offset = flight * 0.5 * options.strip_spacing / options.num_flights;
    for (int strip = 0; strip < options.strips_per_flight; ++strip) {
      const bool forward = strip % 2 == 0;
      for (int k = 0; k < options.images_per_strip; ++k) {
        const int along = forward ? k : options.images_per_strip - 1 - k;
        const Eigen::Vector3d center(along * options.image_spacing,
                                     strip * options.strip_spacing + offset,
                                     options.altitude + 2.0 * flight);
        RegisteredImage image;
        image.image_id = static_cast<image_t>(scene.ground_truth.size());
        image.camera = camera;
        image.camera.camera_id = 0;
        image.cam_from_world = NadirCamFromWorld(center, forward ? 0.0 : M_PI);
        scene.ground_truth.push_back(image);
      }
    }
  }
  const size_t num_images = scene.ground_truth.size();

  // Proximity graph: footprint overlap by horizontal distance.
  scene.graph = ProximityGraph(num_images);
  std::vector<Eigen::Vector3d> centers(num_images);
  for (size_t i = 0; i < num_images; ++i) centers[i] = scene.ground_truth[i].ProjectionCenter();
  for (image_t i = 0; i < num_images; ++i) {
    for (image_t j = i + 1; j < num_images; ++j) {
      const double distance = (centers[i] - centers[j]).head<2>().norm();
      if (distance >= options.proximity_radius) continue;
      ProximityEdge edge;
      edge.image_id1 = i;
      edge.image_id2 = j;
      edge.kind = j == i + 1 ? EdgeKind::kTemporal : EdgeKind::kRetrieval;
      edge.coverage = 1.0 - distance / options.proximity_radius;
      edge.num_inliers = static_cast<uint32_t>(std::lround(2000 * edge.coverage));
      edge.weight = edge.num_inliers * edge.coverage;
      scene.graph.AddEdge(edge);
    }
  }

  // Chunks: consecutive cores, grown by the outside images most strongly linked to the core,
  // taken round-robin over the neighbouring chunks they belong to, so that a chunk overlaps all
  // of its neighbours and not only the strongest one.
  const size_t core_size = static_cast<size_t>(options.chunk_core_size);
  for (size_t start = 0; start < num_images; start += core_size) {
    Chunk chunk;
    chunk.chunk_id = static_cast<chunk_t>(scene.chunks.size());
    const size_t end = std::min(num_images, start + core_size);
    for (size_t i = start; i < end; ++i) chunk.core_images.push_back(static_cast<image_t>(i));
    // Best link of each outside image to the core, grouped by the chunk owning the image.
    std::map<size_t, std::map<image_t, double>> by_owner;
    for (image_t i : chunk.core_images) {
      for (uint32_t e : scene.graph.IncidentEdges(i)) {
        const ProximityEdge& edge = scene.graph.edges()[e];
        const image_t other = edge.image_id1 == i ? edge.image_id2 : edge.image_id1;
        if (other >= start && other < end) continue;
        double& best = by_owner[other / core_size][other];
        best = std::max(best, edge.weight);
      }
    }
    std::vector<std::vector<std::pair<double, image_t>>> queues;
    for (const auto& [owner, candidates] : by_owner) {
      std::vector<std::pair<double, image_t>> queue;
      for (const auto& [image, weight] : candidates) queue.emplace_back(weight, image);
      std::sort(queue.begin(), queue.end(), [](const auto& a, const auto& b) {
        return a.first != b.first ? a.first > b.first : a.second < b.second;
      });
      queues.push_back(std::move(queue));
    }
    std::sort(queues.begin(), queues.end(),
              [](const auto& a, const auto& b) { return a.front().first > b.front().first; });
    chunk.members = chunk.core_images;
    for (size_t round = 0; chunk.members.size() < static_cast<size_t>(options.chunk_max_size); ++round) {
      bool added = false;
      for (const auto& queue : queues) {
        if (round >= queue.size()) continue;
        if (chunk.members.size() >= static_cast<size_t>(options.chunk_max_size)) break;
        chunk.members.push_back(queue[round].second);
        added = true;
      }
      if (!added) break;
    }
    scene.chunks.push_back(std::move(chunk));
  }

  // Landmarks on the terrain over the surveyed area.
  double max_x = 0, max_y = 0;
  for (const Eigen::Vector3d& c : centers) {
    max_x = std::max(max_x, c.x());
    max_y = std::max(max_y, c.y());
  }
  const double margin = options.altitude;
  scene.landmarks.resize(options.dense ? 0 : options.num_landmarks, 3);
  for (Eigen::Index k = 0; k < scene.landmarks.rows(); ++k) {
    const double x = -margin + rng.Uniform() * (max_x + 2 * margin);
    const double y = -margin + rng.Uniform() * (max_y + 2 * margin);
    scene.landmarks.row(k) << x, y, SyntheticTerrainHeight(x, y, options.terrain_amplitude);
  }

  // Predictions in random chunk frames.
  const double scale_x = static_cast<double>(options.image_width) / options.model_width;
  const double scale_y = static_cast<double>(options.image_height) / options.model_height;
  const Camera model_camera =
      camera.Rescaled(1.0 / scale_x, 1.0 / scale_y, options.model_width, options.model_height);
  for (const Chunk& chunk : scene.chunks) {
    const double log_scale = std::log(options.max_chunk_scale) * (2.0 * rng.Uniform() - 1.0);
    const Sim3d chunk_from_world(std::exp(log_scale), RandomRotation(rng),
                                 Eigen::Vector3d(rng.Normal(), rng.Normal(), rng.Normal()) * 50.0);
    scene.chunk_from_world.push_back(chunk_from_world);
    ChunkPrediction prediction;
    prediction.chunk_id = chunk.chunk_id;
    prediction.backbone = "synthetic";
    prediction.width = options.model_width;
    prediction.height = options.model_height;
    prediction.confidence_kind = ConfidenceKind::kOther;
    for (image_t image_id : chunk.members) {
      const RegisteredImage& truth = scene.ground_truth[image_id];
      ImagePrediction image;
      image.image_id = image_id;
      Rigid3d cam_from_world = truth.cam_from_world;
      if (options.rotation_noise_deg > 0 || options.translation_noise > 0) {
        const Rigid3d world_from_cam = cam_from_world.Inverse();
        const Eigen::Vector3d noisy_center =
            world_from_cam.translation +
            options.translation_noise * Eigen::Vector3d(rng.Normal(), rng.Normal(), rng.Normal());
        cam_from_world = Rigid3d(SmallRotation(rng, options.rotation_noise_deg) *
                                     world_from_cam.rotation,
                                 noisy_center)
                             .Inverse();
      }
      image.cam_from_chunk = chunk_from_world.TransformCameraPose(cam_from_world);
      image.K = model_camera.K();
      image.to_original.scale_x = scale_x;
      image.to_original.scale_y = scale_y;
      image.to_original.offset_x = 0.5 * (scale_x - 1.0);
      image.to_original.offset_y = 0.5 * (scale_y - 1.0);
      image.to_original.original_width = options.image_width;
      image.to_original.original_height = options.image_height;
      const auto noisy_depth = [&](double depth) {
        if (options.depth_outlier_fraction > 0 && rng.Uniform() < options.depth_outlier_fraction) {
          return depth * (0.3 + 1.4 * rng.Uniform());
        }
        return depth * (1.0 + options.depth_noise * rng.Normal());
      };
      if (options.dense) {
        const int w = options.model_width, h = options.model_height;
        image.depth.resize(h, w);
        image.confidence.resize(h, w);
        image.confidence_normalized.resize(h, w);
        image.valid.setOnes(h, w);
        image.colors.resize(static_cast<Eigen::Index>(h) * w, 3);
        for (int v = 0; v < h; ++v) {
          for (int u = 0; u < w; ++u) {
            const double depth = RayTerrainDepth(truth.cam_from_world, model_camera, u, v,
                                                 options.terrain_amplitude);
            image.depth(v, u) = static_cast<float>(chunk_from_world.scale * noisy_depth(depth));
            image.confidence(v, u) = 1.0f;
            image.confidence_normalized(v, u) = 1.0f;
            const uint8_t shade = static_cast<uint8_t>(64 + (u * 191) / std::max(1, w - 1));
            image.colors.row(static_cast<Eigen::Index>(v) * w + u) << shade, shade, 128;
          }
        }
      } else {
        for (Eigen::Index k = 0; k < scene.landmarks.rows(); ++k) {
          const Eigen::Vector3d in_cam =
              truth.cam_from_world * Eigen::Vector3d(scene.landmarks.row(k).transpose());
          if (in_cam.z() <= 0) continue;
          const Eigen::Vector2d pixel = model_camera.ImgFromCam(in_cam);
          if (pixel.x() < 0 || pixel.y() < 0 || pixel.x() > options.model_width - 1 ||
              pixel.y() > options.model_height - 1) {
            continue;
          }
          KeypointSample sample;
          sample.keypoint_id = static_cast<uint32_t>(k);
          sample.u = pixel.x();
          sample.v = pixel.y();
          sample.depth = chunk_from_world.scale * noisy_depth(in_cam.z());
          sample.confidence = 1.0f;
          image.keypoints.push_back(sample);
        }
      }
      prediction.images.push_back(std::move(image));
    }
    scene.predictions.push_back(std::move(prediction));
  }
  return scene;
}

}  // namespace g3ar
