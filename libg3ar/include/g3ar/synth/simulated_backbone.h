// SimulatedBackbone: a simulator of a feed-forward geometry backbone, for evaluating graph
// construction, chunking and merging at scale without weights or GPUs. For a chunk of a synthetic
// survey it returns what VGGT / Pi3 / DA3 would: cameras and dense depth at model resolution,
// in a random chunk frame (random rotation, translation and scale), with per-image pose noise,
// multiplicative depth noise with outliers and edge bleeding, a confidence that falls with the
// error, and an optional focal error. It is not a neural network and is named so everywhere.
#pragma once

#include <map>
#include <memory>
#include <mutex>
#include <string>

#include "g3ar/backbone/backbone.h"
#include "g3ar/core/sim3.h"
#include "g3ar/synth/survey.h"

namespace g3ar {

struct SimulatedBackboneOptions {
  std::string name = "simulated";  // the backbone name predictions carry (presets: simulated-NAME)
  int model_width = 518, model_height = 392;  // VGGT's 518-wide input
  // Pose noise per image: rotation (degrees, random axis) and camera-centre error as a fraction
  // of the chunk's extent (RMS distance of its cameras from their centroid).
  double rotation_noise_deg = 0.2;
  double translation_noise = 0.005;  // camera-centre error, a fraction of the chunk extent
  // Depth: multiplicative Gaussian noise (relative std), a fraction of outlier pixels scaled by
  // a factor in [0.5, 1.5], and bleeding across depth edges (pixels within `edge_bleeding_px` of a
  // discontinuity take a blend of both sides).
  double depth_noise = 0.02;
  double depth_outlier_fraction = 0.02;  // share of depth pixels made outliers
  int edge_bleeding_px = 2;  // pixels either side of a depth edge that blend both sides
  // Focal error: one relative factor per chunk (std), applied to every predicted K.
  double focal_error = 0.0;
  // Chunk frame: scale log-uniform in [1/max_chunk_scale, max_chunk_scale], random rotation,
  // translation ~ N(0, chunk extent).
  double max_chunk_scale = 3.0;
  bool colors = true;  // render RGB at model resolution into the prediction
  uint64_t seed = 0;  // noise seed, mixed with the chunk id (each chunk reproducible)

  // "exact" (no noise), "vggt", "pi3", "da3": error levels in the ratios of the paper's
  // end-to-end results (ATE RMSE 1.855 / 0.733 / 0.653 with G3AR).
  static SimulatedBackboneOptions Preset(const std::string& name);
  void Check() const;
};

class SimulatedBackbone : public Backbone {
 public:
  SimulatedBackbone(std::shared_ptr<const SyntheticSurvey> survey, SimulatedBackboneOptions options);

  std::string Name() const override { return options_.name; }
  // Images are matched to the survey by name; an image the survey does not know is an error.
  ChunkPrediction Predict(const ImageCollection& images, const Chunk& chunk) override;

  // The true chunk_from_world of each chunk predicted so far (what the merge must undo).
  std::map<chunk_t, Sim3d> ChunkFrames() const;
  const SimulatedBackboneOptions& options() const { return options_; }

 private:
  std::shared_ptr<const SyntheticSurvey> survey_;
  SimulatedBackboneOptions options_;
  mutable std::mutex mutex_;
  std::map<chunk_t, Sim3d> chunk_frames_;
};

// Makes `simulated[:FAMILY]` a backbone spec (backbone_registry.h): the simulator of the
// synthetic dataset named by DATASET/gt/survey.json (`g3ar synth` writes it), one survey shared
// by the workers while they use it. RegisterBuiltinBackbones (pipeline.h) calls it.
void RegisterSimulatedBackbone();

}  // namespace g3ar
