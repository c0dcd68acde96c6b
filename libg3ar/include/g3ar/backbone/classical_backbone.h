// The classical backbone: chunk-local structure from motion on the CPU, with no weights
// (docs/backbones.md, "The backbone contract": a sparse prediction). It reuses the features of the feature
// store and the verified inlier matches of the proximity graph, verifies the pairs inside the
// chunk that the graph never tried (two images with common neighbours in the chunk), and
// reconstructs the chunk incrementally (classical/incremental_mapper.h). Each triangulated
// keypoint becomes a KeypointSample whose keypoint_id is the feature index, the same in every
// chunk, so two chunks sharing an image align on exactly corresponding points.
//
// Intrinsics: one camera per distinct (image size, prior) in the chunk, initialised from the
// image's prior (CameraFromPrior: manifest pixels, focal_mm + sensor width, 35 mm equivalent,
// else kDefaultFocalFactor x the longer side) and refined by bundle adjustment.
#pragma once

#include <memory>
#include <string>
#include <unordered_set>
#include <vector>

#include "g3ar/backbone/backbone.h"
#include "g3ar/backbone/classical/incremental_mapper.h"
#include "g3ar/core/image_metadata.h"
#include "g3ar/features/feature_store.h"
#include "g3ar/graph/graph_builder.h"

namespace g3ar {

struct ClassicalBackboneOptions {
  MapperOptions mapper;  // the incremental SfM run on each chunk
  // Initial focal length, x the longer image side, of images without a focal prior.
  double default_focal_factor = kDefaultFocalFactor;
  // Verify chunk pairs the graph never tried that have >= min_common_neighbours common
  // neighbours among the chunk's images, at most max_new_pairs_per_image per image (the pairs
  // with the most common neighbours first); they add tracks the graph's sparser edges miss.
  bool verify_new_pairs = true;
  int min_common_neighbours = 2;    // common graph neighbours a new pair needs
  int max_new_pairs_per_image = 2;  // new pairs verified per image (0: none)
  // Images of the chunk that no match ties to its largest group (a partition need not be
  // connected inside its chunk) get up to this many bridge pairs verified: the images of the
  // largest group sharing the most graph neighbours with them (outside the chunk too), then the
  // nearest by GPS. 0: none.
  int bridge_pairs_per_image = 3;
  // Images tied to fewer than weak_image_pairs other images of the chunk also get the chunk pairs
  // the graph tried and turned down whose verification found >= weak_pair_min_inliers inliers,
  // verified again here (the graph keeps no inliers of rejected pairs). The graph rejects a pair
  // for a small w_ij, often a small overlap (coverage) rather than few inliers: what chunk
  // selection must not trust, but what structure from motion can use (COLMAP keeps pairs from 15
  // inliers on). This registers images at strip ends and turns. 0: off.
  int weak_image_pairs = 3;
  int weak_pair_min_inliers = 30;  // inliers a turned-down pair needs to be verified again
  VerificationOptions verification;  // for those pairs (tau: the matcher's unless set)
  // Confidence of a sample: (1 - 1 / track length) x exp(-(error / confidence_error_px)^2 / 2).
  double confidence_error_px = 1.0;
  void Check() const;
};

// What one Predict did (benchmarks, reports).
struct ClassicalChunkReport {
  chunk_t chunk_id = kInvalidChunkId;
  size_t images = 0, registered = 0;
  size_t graph_pairs = 0;                  // pairs with graph inliers inside the chunk
  size_t new_pairs_tried = 0, new_pairs_verified = 0;  // pairs verified here, bridges included
  size_t match_components = 1;  // groups of the chunk's match graph before bridging
  size_t bridge_pairs = 0;      // verified pairs that bridge them
  size_t weak_pairs = 0;        // graph-rejected pairs used for weakly tied images
  size_t tracks = 0, points = 0, observations = 0;
  double mean_reprojection_error_px = 0;
  std::vector<Camera> cameras;             // refined, one per intrinsics group
  std::vector<FocalSource> focal_sources;  // where each camera's initial focal length came from
  double seconds_features = 0, seconds_verification = 0, seconds_mapping = 0, seconds_total = 0;
};

class ClassicalBackbone : public Backbone {
 public:
  // `features`, `matcher` and `graph` must outlive the backbone; `features` must hold (or be able
  // to extract) the features the graph was built from.
  ClassicalBackbone(const FeatureStore& features, const Matcher& matcher, const GraphBuildResult& graph,
                    ClassicalBackboneOptions options = {});

  std::string Name() const override { return "classical"; }
  // Throws std::runtime_error when the chunk cannot be reconstructed at all (no initial pair:
  // no matches, or no parallax); images that do not register are marked unregistered.
  ChunkPrediction Predict(const ImageCollection& images, const Chunk& chunk) override;

  const ClassicalChunkReport& last_report() const { return last_report_; }
  const ClassicalBackboneOptions& options() const { return options_; }

 private:
  const FeatureStore& features_;
  const Matcher& matcher_;
  const GraphBuildResult& graph_;
  ClassicalBackboneOptions options_;
  std::unordered_set<uint64_t> tried_pairs_;
  ClassicalChunkReport last_report_;
};

}  // namespace g3ar
