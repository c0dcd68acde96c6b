// Synthetic chunk layouts with exact ground truth for the merge stage: a nadir lawnmower survey
// over a smooth terrain, a proximity graph from footprint overlap, chunks (sequential cores
// expanded by their highest-proximity outside neighbours) and per-chunk predictions expressed in
// random Sim(3) chunk frames, as feed-forward backbones output them, with optional noise.
// The full scene generator (textured city, renderer, flight plans) builds on this in synth/.
#pragma once

#include <cstdint>
#include <vector>

#include "g3ar/backbone/chunk_prediction.h"
#include "g3ar/chunking/chunk.h"
#include "g3ar/core/reconstruction.h"
#include "g3ar/graph/proximity_graph.h"
#include "g3ar/estimators/sim3_solver.h"

namespace g3ar {

struct SyntheticChunksOptions {
  // Survey: `num_flights` flights of `strips_per_flight` parallel strips, alternating direction.
  int num_flights = 2;
  int strips_per_flight = 4;    // parallel strips of each flight
  int images_per_strip = 16;    // exposures along each strip
  double image_spacing = 12.0;  // metres between exposures along a strip
  double strip_spacing = 25.0;  // metres between strips
  double altitude = 80.0;       // metres above the terrain datum
  double terrain_amplitude = 6.0;    // metres: scale of the terrain's undulation
  double horizontal_fov_deg = 70.0;  // degrees, of the pinhole camera
  int image_width = 1600, image_height = 1200;  // original images

  // Chunks: cores of `chunk_core_size` consecutive images, grown to `chunk_max_size` members.
  int chunk_core_size = 20;
  int chunk_max_size = 26;  // members: cores grow by their most linked outside images
  // Proximity: images closer than this (metres, horizontally) are linked.
  double proximity_radius = 40.0;

  // Predictions: dense rasters at model resolution, or sparse samples of terrain landmarks.
  bool dense = false;
  int model_width = 64, model_height = 48;  // pixels of the predictions
  int num_landmarks = 4000;  // sparse mode: terrain points over the surveyed area

  // Noise of the simulated predictions (all zero: exact).
  double rotation_noise_deg = 0.0;    // per image, random axis
  double translation_noise = 0.0;     // per image, metres (scaled into chunk units)
  double depth_noise = 0.0;           // multiplicative, relative standard deviation
  double depth_outlier_fraction = 0.0;  // share of depths scaled by a factor in [0.3, 1.7]
  // Random chunk frames: scale drawn log-uniformly in [1/max_chunk_scale, max_chunk_scale].
  double max_chunk_scale = 4.0;
  uint64_t seed = 0;  // seeds landmarks, chunk frames and noise

  void Check() const;
};

struct SyntheticChunks {
  std::vector<RegisteredImage> ground_truth;  // per image: camera and true cam_from_world
  ProximityGraph graph;
  std::vector<Chunk> chunks;
  std::vector<ChunkPrediction> predictions;   // one per chunk, same order
  std::vector<Sim3d> chunk_from_world;        // the true frame of each chunk
  Points3d landmarks;                         // terrain points (world frame), sparse mode
};

SyntheticChunks MakeSyntheticChunks(const SyntheticChunksOptions& options);

// The terrain surface the synthetic survey flies over: z = h(x, y), metres.
double SyntheticTerrainHeight(double x, double y, double amplitude);

}  // namespace g3ar
