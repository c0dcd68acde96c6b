// Puts every chunk in one frame (docs/merge.md): for each edge of an alignment forest,
// a robust Sim(3) from the images both chunks predicted (same image, same pixel for dense
// rasters; same keypoint for sparse samples); composing them from each tree's reference chunk
// gives world_from_chunk; each image's camera comes from the chunk where it is a core member.
// An edge that cannot be aligned (missing prediction, too few shared points, solver failure,
// high residual) is reported and cuts its subtree off as a separate component: nothing is
// dropped silently.
#pragma once

#include <array>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "g3ar/backbone/chunk_prediction.h"
#include "g3ar/chunking/chunk.h"
#include "g3ar/core/reconstruction.h"
#include "g3ar/core/sim3.h"
#include "g3ar/merge/chunk_graph.h"
#include "g3ar/estimators/pose_graph.h"
#include "g3ar/estimators/sim3_solver.h"

namespace g3ar {

struct ChunkAssemblerOptions {
  Sim3SolverOptions sim3;  // the robust Sim(3) estimate of each edge (IRLS, kernel, delta)
  // Dense rasters: correspondences are taken every `pixel_stride` pixels in x and y.
  int pixel_stride = 4;
  // An edge with fewer usable correspondences is not aligned.
  size_t min_correspondences = 30;
  // An edge whose median residual exceeds this fraction of the target points' RMS spread
  // (distance to their centroid) is rejected as a bad alignment. The median, not the RMS, so
  // that the outliers the robust kernel discounts do not reject a good alignment.
  double max_relative_residual = 0.1;
  // Points merged into the cloud: every `point_stride`-th pixel of each image's core chunk with
  // normalised confidence >= min_point_confidence. merge_points = false skips the cloud.
  bool merge_points = true;
  int point_stride = 2;              // pixels between cloud points in x and y (dense images)
  double min_point_confidence = 0.0;  // normalised confidence a cloud point needs
  // Threads for the per-edge Sim(3) solves (<= 0: all cores).
  int num_threads = -1;
  // A forest edge that fails to align: up to this many of the failed chunk's other chunk-graph
  // edges (best eta first, to chunks outside its subtree that are placed) are tried before its
  // subtree starts a component of its own (ReattachFailedEdges; 0: none). The pipeline's merge
  // does this for G3AR's maximum spanning tree only, not for the baselines' chains.
  int max_alternative_edges = 3;
  // Optional global refinement after the tree composition (an ablation; off by default): the
  // tree's alignments plus every other adjacent chunk pair's (loop edges) in a Sim(3) pose graph.
  PoseGraphOptions pose_graph;
  void Check() const;
};

enum class AlignmentStatus {
  kAligned,
  kMissingPrediction,   // one of the two chunks has no prediction
  kTooFewPoints,        // fewer than min_correspondences shared points
  kSolverFailed,        // degenerate correspondences (collinear, ...)
  kHighResidual,        // median residual above max_relative_residual
};
const char* AlignmentStatusName(AlignmentStatus status);

struct EdgeAlignment {
  chunk_t parent_chunk = kInvalidChunkId;
  chunk_t child_chunk = kInvalidChunkId;
  int graph_edge = -1;  // ChunkGraph edge index
  size_t shared_images = 0;
  size_t correspondences = 0;
  Sim3d parent_from_child;
  Sim3SolverStats stats;
  double relative_residual = 0;  // median residual / RMS spread of the parent points
  AlignmentStatus status = AlignmentStatus::kAligned;
  std::string message;  // why it failed, empty when aligned

  bool ok() const { return status == AlignmentStatus::kAligned; }
};

struct AssemblyResult {
  Reconstruction reconstruction;
  std::vector<EdgeAlignment> alignments;  // one per forest edge, in composition order
  // Per chunk (index as in the ChunkGraph): its frame in its component's world, when placed.
  std::vector<std::optional<Sim3d>> world_from_chunk;
  std::vector<int> chunk_component;        // component index per chunk, -1 if not placed
  std::vector<chunk_t> missing_chunks;     // chunks without a (valid) prediction
  // Predictions Assemble() set aside because they break the contract, with the reason; their
  // chunks are also in missing_chunks.
  std::vector<std::pair<chunk_t, std::string>> rejected_predictions;
  std::vector<image_t> unplaced_images;    // member images no available chunk registered
  size_t images_from_fallback_chunk = 0;   // placed by a chunk other than their core chunk
  // Loop edges' alignments (pose-graph refinement only) and what the refinement did.
  std::vector<EdgeAlignment> loop_alignments;
  std::optional<PoseGraphSummary> pose_graph;

  size_t NumFailedAlignments() const;
};

// Correspondences of two chunks' shared images: row i of `child_points` (child frame) and of
// `parent_points` (parent frame) are the same surface point; confidences are normalised.
struct ChunkCorrespondences {
  Points3d child_points;
  Points3d parent_points;
  Eigen::VectorXd child_confidence;
  Eigen::VectorXd parent_confidence;
};

// Where alignments read the chunks' predictions, by chunk-graph index: held in memory
// (Assemble), or read from files on demand with a bounded cache (the streaming merge,
// streaming_merge.h).
class PredictionSource {
 public:
  virtual ~PredictionSource() = default;
  // Whether chunk `index` has a usable prediction (nothing is read).
  virtual bool Has(uint32_t index) const = 0;
  // Its prediction; nullptr when it turns out unreadable, in which case the source sets it aside
  // (SetAsidePrediction) and Has(index) is false from then on.
  virtual std::shared_ptr<const ChunkPrediction> Get(uint32_t index) = 0;
  // Whether Get may be called from several threads at once.
  virtual bool ConcurrentReads() const { return false; }
};

// Records that the prediction of `chunk` takes no part in the merge, and why (a warning, and
// an entry of `rejected`, which AssemblyResult and MergeResult report).
void SetAsidePrediction(chunk_t chunk, const std::string& reason,
                        std::vector<std::pair<chunk_t, std::string>>* rejected);

// One alignment to compute: chunk-graph indices of the two chunks and of their edge.
struct ChunkPair {
  uint32_t parent_index = 0;
  uint32_t child_index = 0;
  uint32_t graph_edge = 0;
};

class ChunkAssembler {
 public:
  explicit ChunkAssembler(const ChunkAssemblerOptions& options = {});
  const ChunkAssemblerOptions& options() const { return options_; }

  // The whole merge: align every forest edge, compose, assemble cameras and points.
  // `predictions` may be in any order and may lack chunks (they are reported as missing); each is
  // checked against the contract first, and one that fails (NaN poses, bad raster sizes, ...) is
  // set aside and reported rather than merged. AlignEdges and Compose expect checked predictions.
  AssemblyResult Assemble(const std::vector<Chunk>& chunks, const ChunkGraph& graph,
                          const AlignmentForest& forest,
                          const std::vector<ChunkPrediction>& predictions) const;

  // Step 1: the Sim(3) of each forest edge (parallel over edges).
  std::vector<EdgeAlignment> AlignEdges(const ChunkGraph& graph, const AlignmentForest& forest,
                                        const std::vector<ChunkPrediction>& predictions) const;
  // Step 1b: for each failed alignment of `alignments` (one per forest edge), in composition
  // order, the failed chunk's next best chunk-graph edges (options().max_alternative_edges, by
  // eta) to chunks outside its subtree whose own path to the root aligned are aligned with
  // `align` until one succeeds; that edge then replaces the failed one in `forest` (parent,
  // parent_edge, depth, order) and its alignment the failed one. Returns the chunks re-attached.
  size_t ReattachFailedEdges(const ChunkGraph& graph, AlignmentForest* forest,
                             std::vector<EdgeAlignment>* alignments,
                             const std::function<EdgeAlignment(const ChunkPair&)>& align) const;
  // Steps 2-3 on given alignments (one per forest edge, as AlignEdges returns them). With
  // options().pose_graph.enabled, `loop_alignments` (other chunk-graph edges, LoopEdges) that
  // aligned join the tree's in a pose graph that refines the chunks' poses before the cameras.
  AssemblyResult Compose(const std::vector<Chunk>& chunks, const ChunkGraph& graph,
                         const AlignmentForest& forest,
                         const std::vector<ChunkPrediction>& predictions,
                         std::vector<EdgeAlignment> alignments,
                         std::vector<EdgeAlignment> loop_alignments = {}) const;
  // The chunk-graph edges outside the forest whose chunks are in the same tree (the pose graph's
  // loop edges), in index order.
  static std::vector<uint32_t> LoopEdges(const ChunkGraph& graph, const AlignmentForest& forest);

  // The loop edges' Sim(3)s (LoopEdges), each from chunk_index2 to chunk_index1.
  std::vector<EdgeAlignment> AlignLoopEdges(const ChunkGraph& graph, const AlignmentForest& forest,
                                            const std::vector<ChunkPrediction>& predictions) const;

  // Shared-image correspondences between two predictions (empty when none are usable).
  ChunkCorrespondences FindCorrespondences(const ChunkPrediction& child,
                                           const ChunkPrediction& parent,
                                           const std::vector<image_t>& shared_images) const;
  // One edge: correspondences, robust Sim(3), quality checks.
  EdgeAlignment AlignPair(const ChunkPrediction& child, const ChunkPrediction& parent,
                          const std::vector<image_t>& shared_images) const;
  // The alignment of each pair, in order, reading predictions from `source` (in parallel when
  // it allows). Neither end is read when the other has no prediction; a pair with an end
  // without one is reported kMissingPrediction.
  std::vector<EdgeAlignment> AlignChunkPairs(const ChunkGraph& graph, const std::vector<ChunkPair>& pairs,
                                             PredictionSource& source) const;
  // The forest's edges (parent, child) in composition order, then (LoopEdges) the loop edges.
  static std::vector<ChunkPair> TreePairs(const AlignmentForest& forest);
  static std::vector<ChunkPair> LoopPairs(const ChunkGraph& graph, const AlignmentForest& forest);


  // Adds to the cloud the points of the images `prediction` placed (source_chunk is its chunk):
  // every `stride`-th pixel of a dense image (a sparse one: its keypoints) with normalised
  // confidence >= min_point_confidence, in the world frame. Compose calls it per chunk; a caller
  // that streams predictions from disk (the pipeline) composes without points and calls it once
  // per loaded chunk (streaming_merge.h).
  // `sparse_color` (optional) colours a sparse sample from its image: (image id, pixel of the
  // original image) -> RGB, or nullopt when it has none (the point stays black).
  using SparseColor =
      std::function<std::optional<Eigen::Matrix<uint8_t, 3, 1>>(image_t, const Eigen::Vector2d& original_pixel)>;
  void AppendPoints(Reconstruction* reconstruction, const ChunkPrediction& prediction,
                    const Sim3d& world_from_chunk, int stride, const SparseColor& sparse_color = {}) const;

 private:
  void RefineChunkPoses(const ChunkGraph& graph, const std::vector<EdgeAlignment>& tree_alignments,
                        std::vector<EdgeAlignment> loop_alignments,
                        const std::vector<const ChunkPrediction*>& prediction_of, AssemblyResult* result) const;
  ChunkAssemblerOptions options_;
};

}  // namespace g3ar
