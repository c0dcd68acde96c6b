// The merge stage over chunk predictions on disk: the planned chunks and the rescue chunks, the
// alignment forest over those with a usable prediction, the Sim(3) of each forest edge (and of
// the loop edges, for the pose graph), the composition, the point cloud and the georeference.
// A survey's predictions do not fit in memory, so they are read in three passes: every file's
// head (poses, intrinsics, registration; no rasters), then each forest edge's two chunks with
// the rasters of their shared images only (a cache of three), then each placed chunk once for
// its points. ChunkAssembler does the same work on predictions held in memory; both align
// through ChunkAssembler::AlignChunkPairs.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "g3ar/chunking/chunk.h"
#include "g3ar/core/image_collection.h"
#include "g3ar/core/reconstruction.h"
#include "g3ar/estimators/pose_graph.h"
#include "g3ar/graph/proximity_graph.h"
#include "g3ar/merge/chunk_assembler.h"
#include "g3ar/merge/chunk_graph.h"
#include "g3ar/merge/georeference.h"
#include "g3ar/refine/global_refinement.h"

namespace g3ar {

struct MergeStageOptions {
  // Which chunk pairs are aligned: G3AR's maximum spanning tree of the chunk graph, or a
  // baseline's chain (chunk order, similarity path).
  AlignmentTopology topology = AlignmentTopology::kMaximumSpanningTree;
  ChunkAssemblerOptions assembler;  // the Sim(3) of each edge, its checks, the points
  // The point stride is raised until the merged cloud holds at most this many points (dense
  // backbones on thousands of images would otherwise give billions).
  size_t max_points = 20000000;
  // Place each component in a local ENU frame in metres when its images carry GPS.
  bool georeference = true;
  GeoreferenceOptions georeference_options;  // the fit of the reconstruction to the GPS positions
  // The global refinement the merge ends with (refine/global_refinement.h), when the inputs carry
  // the graph's matches and keypoints: tracks, triangulation, global bundle adjustment.
  RefineOptions refine;
  void Check() const;
};

// The merge stage's result (the pipeline keeps it as merge/reconstruction.g3r and merge/merge.json).
struct MergeResult {
  Reconstruction reconstruction;
  std::vector<EdgeAlignment> alignments;  // one per spanning-forest edge
  // merge.assembler.pose_graph.enabled: the loop edges' alignments and the refinement's summary.
  std::vector<EdgeAlignment> loop_alignments;
  std::optional<PoseGraphSummary> pose_graph;
  std::vector<chunk_t> reference_chunks;  // per component
  std::vector<chunk_t> missing_chunks;    // planned chunks without a usable prediction
  std::vector<std::pair<chunk_t, std::string>> rejected_predictions;
  std::vector<image_t> unplaced_images;   // images no aligned chunk registered
  std::vector<chunk_t> rescue_chunks;     // rescue chunks that took part (ids after the plan's)
  std::vector<GeoreferenceResult> georeference;
  std::optional<RefineSummary> refinement;  // when the refinement ran
  int point_stride = 0;                   // the stride the cloud was merged with
  size_t num_images = 0;                  // in the collection
  // The component with the most images (exports default to it).
  uint32_t LargestComponent() const;
};

// What the merge reads.
struct MergeInputs {
  const ImageCollection& images;
  const ProximityGraph& graph;
  const std::vector<Chunk>& planned;  // the chunk plan, ids 0 .. n-1
  // Rescue chunks (ids after the plan's, chunking/rescue.h): one that has a prediction takes its
  // core images from the planned chunks, which did not register them.
  const std::vector<Chunk>& rescue;
  const std::vector<chunk_t>& present;  // chunks with a prediction file, ascending
  std::function<std::filesystem::path(chunk_t)> prediction_path;
  // For the refinement (options.refine): the graph stage's inlier matches and the keypoints they
  // index. Without them the merged model is not refined.
  const PairInlierMatches* matches = nullptr;
  KeypointSource keypoints;
  FeatureAccess features;  // for the refinement's pose-guided matching (empty: none)
};

// The whole merge. A prediction that cannot be read, breaks the contract or does not match its
// chunk is set aside and reported (rejected_predictions, missing_chunks); damaged rasters of a
// placed chunk's points leave out those points only. options.assembler.num_threads must be
// resolved (not -1) by the caller when it wants all cores.
MergeResult MergePredictions(const MergeInputs& inputs, const MergeStageOptions& options);

}  // namespace g3ar
