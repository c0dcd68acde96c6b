#include "g3ar/merge/chunk_assembler.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <unordered_map>
#include <unordered_set>

#include "g3ar/core/error.h"
#include "g3ar/core/logging.h"
#include "g3ar/core/progress.h"
#include "g3ar/core/threading.h"

namespace g3ar {
namespace {

// What unprojecting a pixel of one image needs, computed once per image.
struct Unprojector {
  explicit Unprojector(const ImagePrediction& image)
      : chunk_from_cam(image.cam_from_chunk.Inverse()),
        rotation(chunk_from_cam.rotation.toRotationMatrix()),
        fx(image.K(0, 0)), fy(image.K(1, 1)), cx(image.K(0, 2)), cy(image.K(1, 2)) {}

  Eigen::Vector3d operator()(double u, double v, double depth) const {
    const Eigen::Vector3d in_cam(depth * (u - cx) / fx, depth * (v - cy) / fy, depth);
    return rotation * in_cam + chunk_from_cam.translation;
  }

  Rigid3d chunk_from_cam;
  Eigen::Matrix3d rotation;
  double fx, fy, cx, cy;
};

// Nearest pixel of `target` (raster of `target_chunk`) for a model pixel of `source`, via the
// original image; false when it falls outside or is invalid.
bool CorrespondingPixel(const ImagePrediction& source, const ImagePrediction& target,
                        const ChunkPrediction& target_chunk, double u, double v, int* target_u,
                        int* target_v) {
  const Eigen::Vector2d in_target =
      target.to_original.Invert(source.to_original.Apply(Eigen::Vector2d(u, v)));
  const long tu = std::lround(in_target.x()), tv = std::lround(in_target.y());
  if (tu < 0 || tv < 0 || tu >= target_chunk.width || tv >= target_chunk.height) return false;
  if (!target.valid(tv, tu)) return false;
  *target_u = static_cast<int>(tu);
  *target_v = static_cast<int>(tv);
  return true;
}

class CorrespondenceBuffer {
 public:
  void Add(const Eigen::Vector3d& child_point, const Eigen::Vector3d& parent_point,
           double child_confidence, double parent_confidence) {
    child_.insert(child_.end(), child_point.data(), child_point.data() + 3);
    parent_.insert(parent_.end(), parent_point.data(), parent_point.data() + 3);
    child_confidence_.push_back(child_confidence);
    parent_confidence_.push_back(parent_confidence);
  }
  ChunkCorrespondences Finish() const {
    ChunkCorrespondences out;
    const Eigen::Index n = static_cast<Eigen::Index>(child_confidence_.size());
    out.child_points = Eigen::Map<const Points3d>(child_.data(), n, 3);
    out.parent_points = Eigen::Map<const Points3d>(parent_.data(), n, 3);
    out.child_confidence = Eigen::Map<const Eigen::VectorXd>(child_confidence_.data(), n);
    out.parent_confidence = Eigen::Map<const Eigen::VectorXd>(parent_confidence_.data(), n);
    return out;
  }

 private:
  std::vector<double> child_, parent_, child_confidence_, parent_confidence_;
};

double RmsSpread(const Points3d& points) {
  const Eigen::RowVector3d mean = points.colwise().mean();
  return std::sqrt((points.rowwise() - mean).rowwise().squaredNorm().mean());
}

}  // namespace

const char* AlignmentStatusName(AlignmentStatus status) {
  switch (status) {
    case AlignmentStatus::kAligned:
      return "aligned";
    case AlignmentStatus::kMissingPrediction:
      return "missing_prediction";
    case AlignmentStatus::kTooFewPoints:
      return "too_few_points";
    case AlignmentStatus::kSolverFailed:
      return "solver_failed";
    case AlignmentStatus::kHighResidual:
      return "high_residual";
  }
  return "unknown";
}

void ChunkAssemblerOptions::Check() const {
  sim3.Check();
  pose_graph.Check();
  G3AR_CHECK_ARG(pixel_stride >= 1, "ChunkAssemblerOptions.pixel_stride must be >= 1, got {}",
                 pixel_stride);
  G3AR_CHECK_ARG(max_alternative_edges >= 0, "ChunkAssemblerOptions.max_alternative_edges must be >= 0, got {}",
                 max_alternative_edges);
  G3AR_CHECK_ARG(min_correspondences >= 3,
                 "ChunkAssemblerOptions.min_correspondences must be >= 3, got {}",
                 min_correspondences);
  G3AR_CHECK_ARG(std::isfinite(max_relative_residual) && max_relative_residual > 0,
                 "ChunkAssemblerOptions.max_relative_residual must be > 0, got {}",
                 max_relative_residual);
  G3AR_CHECK_ARG(point_stride >= 1, "ChunkAssemblerOptions.point_stride must be >= 1, got {}",
                 point_stride);
  G3AR_CHECK_ARG(min_point_confidence >= 0 && min_point_confidence <= 1,
                 "ChunkAssemblerOptions.min_point_confidence must be in [0, 1], got {}",
                 min_point_confidence);
}

size_t AssemblyResult::NumFailedAlignments() const {
  return static_cast<size_t>(std::count_if(alignments.begin(), alignments.end(),
                                           [](const EdgeAlignment& a) { return !a.ok(); }));
}

ChunkAssembler::ChunkAssembler(const ChunkAssemblerOptions& options) : options_(options) {
  options_.Check();
}

ChunkCorrespondences ChunkAssembler::FindCorrespondences(
    const ChunkPrediction& child, const ChunkPrediction& parent,
    const std::vector<image_t>& shared_images) const {
  CorrespondenceBuffer buffer;
  const int stride = options_.pixel_stride;
  for (image_t image_id : shared_images) {
    const ImagePrediction* c = child.FindImage(image_id);
    const ImagePrediction* p = parent.FindImage(image_id);
    if (c == nullptr || p == nullptr || !c->registered || !p->registered) continue;
    const Unprojector unproject_child(*c), unproject_parent(*p);
    if (c->IsDense() && p->IsDense()) {
      for (int v = 0; v < child.height; v += stride) {
        for (int u = 0; u < child.width; u += stride) {
          if (!c->valid(v, u)) continue;
          int pu = 0, pv = 0;
          if (!CorrespondingPixel(*c, *p, parent, u, v, &pu, &pv)) continue;
          buffer.Add(unproject_child(u, v, c->depth(v, u)),
                     unproject_parent(pu, pv, p->depth(pv, pu)),
                     c->confidence_normalized(v, u), p->confidence_normalized(pv, pu));
        }
      }
    } else if (!c->IsDense() && !p->IsDense()) {
      std::unordered_map<uint32_t, const KeypointSample*> parent_samples;
      for (const KeypointSample& sample : p->keypoints) parent_samples[sample.keypoint_id] = &sample;
      for (const KeypointSample& sample : c->keypoints) {
        const auto it = parent_samples.find(sample.keypoint_id);
        if (it == parent_samples.end()) continue;
        const KeypointSample& other = *it->second;
        buffer.Add(unproject_child(sample.u, sample.v, sample.depth),
                   unproject_parent(other.u, other.v, other.depth), sample.confidence,
                   other.confidence);
      }
    } else if (!c->IsDense()) {  // sparse child, dense parent
      for (const KeypointSample& sample : c->keypoints) {
        int pu = 0, pv = 0;
        if (!CorrespondingPixel(*c, *p, parent, sample.u, sample.v, &pu, &pv)) continue;
        buffer.Add(unproject_child(sample.u, sample.v, sample.depth),
                   unproject_parent(pu, pv, p->depth(pv, pu)), sample.confidence,
                   p->confidence_normalized(pv, pu));
      }
    } else {  // dense child, sparse parent
      for (const KeypointSample& sample : p->keypoints) {
        int cu = 0, cv = 0;
        if (!CorrespondingPixel(*p, *c, child, sample.u, sample.v, &cu, &cv)) continue;
        buffer.Add(unproject_child(cu, cv, c->depth(cv, cu)),
                   unproject_parent(sample.u, sample.v, sample.depth),
                   c->confidence_normalized(cv, cu), sample.confidence);
      }
    }
  }
  return buffer.Finish();
}

EdgeAlignment ChunkAssembler::AlignPair(const ChunkPrediction& child,
                                        const ChunkPrediction& parent,
                                        const std::vector<image_t>& shared_images) const {
  EdgeAlignment alignment;
  alignment.parent_chunk = parent.chunk_id;
  alignment.child_chunk = child.chunk_id;
  alignment.shared_images = shared_images.size();
  const ChunkCorrespondences correspondences =
      FindCorrespondences(child, parent, shared_images);
  alignment.correspondences = static_cast<size_t>(correspondences.child_points.rows());
  if (alignment.correspondences < options_.min_correspondences) {
    alignment.status = AlignmentStatus::kTooFewPoints;
    alignment.message = fmt::format("{} correspondences from {} shared images (need {})",
                                    alignment.correspondences, shared_images.size(),
                                    options_.min_correspondences);
    return alignment;
  }
  try {
    const Sim3Result result = Sim3Solver(options_.sim3).SolveWithConfidences(
        correspondences.child_points, correspondences.parent_points,
        correspondences.child_confidence, correspondences.parent_confidence);
    alignment.parent_from_child = result.target_from_source;
    alignment.stats = result.stats;
  } catch (const std::invalid_argument& error) {
    alignment.status = AlignmentStatus::kSolverFailed;
    alignment.message = error.what();
    return alignment;
  }
  const double spread = RmsSpread(correspondences.parent_points);
  alignment.relative_residual =
      spread > 0 ? alignment.stats.median_residual / spread : INFINITY;
  if (!(alignment.relative_residual <= options_.max_relative_residual)) {
    alignment.status = AlignmentStatus::kHighResidual;
    alignment.message =
        fmt::format("median residual {:.3g} is {:.3g} of the point spread (max {:.3g})",
                    alignment.stats.median_residual, alignment.relative_residual,
                    options_.max_relative_residual);
  }
  return alignment;
}

namespace {

// Predictions held by the caller (Assemble, AlignEdges): nothing to read, any thread may look.
class InMemoryPredictions : public PredictionSource {
 public:
  InMemoryPredictions(const ChunkGraph& graph, const std::vector<ChunkPrediction>& predictions)
      : graph_(graph) {
    for (const ChunkPrediction& prediction : predictions) by_id_[prediction.chunk_id] = &prediction;
  }
  bool Has(uint32_t index) const override { return Find(index) != nullptr; }
  std::shared_ptr<const ChunkPrediction> Get(uint32_t index) override {
    return std::shared_ptr<const ChunkPrediction>(std::shared_ptr<void>(), Find(index));  // not owned
  }
  bool ConcurrentReads() const override { return true; }

 private:
  const ChunkPrediction* Find(uint32_t index) const {
    const auto it = by_id_.find(graph_.chunk_ids()[index]);
    return it == by_id_.end() ? nullptr : it->second;
  }
  const ChunkGraph& graph_;
  std::unordered_map<chunk_t, const ChunkPrediction*> by_id_;
};

}  // namespace

void SetAsidePrediction(chunk_t chunk, const std::string& reason,
                        std::vector<std::pair<chunk_t, std::string>>* rejected) {
  LogWarning("merge: prediction of chunk {} set aside: {}", chunk, reason);
  rejected->emplace_back(chunk, reason);
}

std::vector<EdgeAlignment> ChunkAssembler::AlignChunkPairs(const ChunkGraph& graph,
                                                           const std::vector<ChunkPair>& pairs,
                                                           PredictionSource& source) const {
  std::vector<EdgeAlignment> alignments(pairs.size());
  ProgressReporter progress("align chunks", pairs.size());
  ParallelFor(pairs.size(), source.ConcurrentReads() ? options_.num_threads : 1, [&](size_t k) {
    const ChunkPair& pair = pairs[k];
    const ChunkGraphEdge& edge = graph.edges()[pair.graph_edge];
    std::shared_ptr<const ChunkPrediction> parent, child;
    if (source.Has(pair.parent_index) && source.Has(pair.child_index)) {
      parent = source.Get(pair.parent_index);
      if (parent) child = source.Get(pair.child_index);
    }
    EdgeAlignment& alignment = alignments[k];
    if (parent && child) {
      alignment = AlignPair(*child, *parent, edge.shared_images);
    } else {
      alignment.parent_chunk = graph.chunk_ids()[pair.parent_index];
      alignment.child_chunk = graph.chunk_ids()[pair.child_index];
      alignment.shared_images = edge.shared_images.size();
      alignment.status = AlignmentStatus::kMissingPrediction;
      alignment.message = fmt::format("no prediction for chunk {}", source.Has(pair.child_index)
                                                                        ? alignment.parent_chunk
                                                                        : alignment.child_chunk);
    }
    alignment.graph_edge = static_cast<int>(pair.graph_edge);
    progress.Advance();
  });
  progress.Finish();
  return alignments;
}

std::vector<ChunkPair> ChunkAssembler::TreePairs(const AlignmentForest& forest) {
  std::vector<ChunkPair> pairs;
  for (uint32_t chunk : forest.order) {
    if (forest.parent[chunk] >= 0) {
      pairs.push_back({static_cast<uint32_t>(forest.parent[chunk]), chunk,
                       static_cast<uint32_t>(forest.parent_edge[chunk])});
    }
  }
  return pairs;
}

std::vector<ChunkPair> ChunkAssembler::LoopPairs(const ChunkGraph& graph, const AlignmentForest& forest) {
  std::vector<ChunkPair> pairs;
  for (uint32_t e : LoopEdges(graph, forest)) {
    pairs.push_back({graph.edges()[e].chunk_index1, graph.edges()[e].chunk_index2, e});
  }
  return pairs;
}

size_t ChunkAssembler::ReattachFailedEdges(const ChunkGraph& graph, AlignmentForest* forest,
                                           std::vector<EdgeAlignment>* alignments,
                                           const std::function<EdgeAlignment(const ChunkPair&)>& align) const {
  if (options_.max_alternative_edges <= 0) return 0;
  const size_t n = forest->parent.size();
  std::vector<int> alignment_of(n, -1);  // index into alignments of each chunk's parent edge
  for (size_t a = 0; a < alignments->size(); ++a) {
    const ChunkGraphEdge& edge = graph.edges()[(*alignments)[a].graph_edge];
    for (uint32_t end : {edge.chunk_index1, edge.chunk_index2}) {
      if (forest->parent_edge[end] == (*alignments)[a].graph_edge) alignment_of[end] = static_cast<int>(a);
    }
  }
  // Placed: the chunk's path to its root aligned all the way.
  const auto placed = [&]() {
    std::vector<uint8_t> result(n, 0);
    for (uint32_t chunk : forest->order) {
      const int parent = forest->parent[chunk];
      result[chunk] = parent < 0 || (result[parent] && alignment_of[chunk] >= 0 &&
                                     (*alignments)[alignment_of[chunk]].ok());
    }
    return result;
  };
  const auto in_subtree = [&](uint32_t chunk, uint32_t root) {
    for (int k = static_cast<int>(chunk); k >= 0; k = forest->parent[k]) {
      if (k == static_cast<int>(root)) return true;
    }
    return false;
  };
  size_t reattached = 0;
  const std::vector<uint32_t> order = forest->order;
  for (uint32_t chunk : order) {
    if (forest->parent[chunk] < 0 || alignment_of[chunk] < 0 || (*alignments)[alignment_of[chunk]].ok()) continue;
    const std::vector<uint8_t> is_placed = placed();
    std::vector<uint32_t> candidates;
    for (uint32_t e : graph.IncidentEdges(chunk)) {
      const ChunkGraphEdge& edge = graph.edges()[e];
      const uint32_t other = edge.chunk_index1 == chunk ? edge.chunk_index2 : edge.chunk_index1;
      if (static_cast<int>(e) == forest->parent_edge[chunk] || !is_placed[other] || in_subtree(other, chunk)) continue;
      candidates.push_back(e);
    }
    std::stable_sort(candidates.begin(), candidates.end(),
                     [&](uint32_t a, uint32_t b) { return graph.edges()[a].eta > graph.edges()[b].eta; });
    if (candidates.size() > static_cast<size_t>(options_.max_alternative_edges)) {
      candidates.resize(static_cast<size_t>(options_.max_alternative_edges));
    }
    const EdgeAlignment& failed = (*alignments)[alignment_of[chunk]];
    for (uint32_t e : candidates) {
      const ChunkGraphEdge& edge = graph.edges()[e];
      const uint32_t other = edge.chunk_index1 == chunk ? edge.chunk_index2 : edge.chunk_index1;
      EdgeAlignment alternative = align({other, chunk, e});
      if (!alternative.ok()) {
        LogInfo("merge: chunk {}: alternative edge to chunk {} failed too ({}: {})", alternative.child_chunk,
                alternative.parent_chunk, AlignmentStatusName(alternative.status), alternative.message);
        continue;
      }
      LogInfo("merge: chunk {} not aligned to chunk {} ({}); aligned to chunk {} instead (eta {:.3g})",
              failed.child_chunk, failed.parent_chunk, AlignmentStatusName(failed.status), alternative.parent_chunk,
              edge.eta);
      alternative.graph_edge = static_cast<int>(e);
      forest->parent[chunk] = static_cast<int>(other);
      forest->parent_edge[chunk] = static_cast<int>(e);
      (*alignments)[alignment_of[chunk]] = std::move(alternative);
      ++reattached;
      break;
    }
  }
  if (reattached == 0) return 0;
  // Parents before children again, and depths, per tree from its root.
  std::vector<std::vector<uint32_t>> children(n);
  for (uint32_t k = 0; k < n; ++k) {
    if (forest->parent[k] >= 0) children[forest->parent[k]].push_back(k);
  }
  forest->order.clear();
  for (uint32_t root : forest->roots) {
    forest->depth[root] = 0;
    forest->order.push_back(root);
    for (size_t next = forest->order.size() - 1; next < forest->order.size(); ++next) {
      const uint32_t k = forest->order[next];
      for (uint32_t child : children[k]) {
        forest->depth[child] = forest->depth[k] + 1;
        forest->order.push_back(child);
      }
    }
  }
  return reattached;
}

std::vector<EdgeAlignment> ChunkAssembler::AlignEdges(
    const ChunkGraph& graph, const AlignmentForest& forest,
    const std::vector<ChunkPrediction>& predictions) const {
  InMemoryPredictions source(graph, predictions);
  return AlignChunkPairs(graph, TreePairs(forest), source);
}

std::vector<EdgeAlignment> ChunkAssembler::AlignLoopEdges(
    const ChunkGraph& graph, const AlignmentForest& forest,
    const std::vector<ChunkPrediction>& predictions) const {
  InMemoryPredictions source(graph, predictions);
  return AlignChunkPairs(graph, LoopPairs(graph, forest), source);
}

std::vector<uint32_t> ChunkAssembler::LoopEdges(const ChunkGraph& graph, const AlignmentForest& forest) {
  std::vector<uint8_t> in_tree(graph.edges().size(), 0);
  for (int e : forest.parent_edge) {
    if (e >= 0) in_tree[e] = 1;
  }
  std::vector<uint32_t> loops;
  for (uint32_t e = 0; e < graph.edges().size(); ++e) {
    const ChunkGraphEdge& edge = graph.edges()[e];
    if (!in_tree[e] && forest.component[edge.chunk_index1] == forest.component[edge.chunk_index2]) {
      loops.push_back(e);
    }
  }
  return loops;
}

void ChunkAssembler::RefineChunkPoses(const ChunkGraph& graph, const std::vector<EdgeAlignment>& tree_alignments,
                                      std::vector<EdgeAlignment> loop_alignments,
                                      const std::vector<const ChunkPrediction*>& prediction_of,
                                      AssemblyResult* result) const {
  const size_t num_chunks = graph.NumChunks();
  // The extent of a chunk's frame: RMS distance of its registered cameras from their centroid.
  const auto extent_of = [&](uint32_t chunk) {
    const ChunkPrediction* prediction = prediction_of[chunk];
    std::vector<Eigen::Vector3d> centres;
    for (const ImagePrediction& image : prediction->images) {
      if (image.registered) centres.push_back(image.cam_from_chunk.Inverse().translation);
    }
    if (centres.size() < 2) return 1.0;
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (const Eigen::Vector3d& c : centres) mean += c;
    mean /= static_cast<double>(centres.size());
    double sum = 0;
    for (const Eigen::Vector3d& c : centres) sum += (c - mean).squaredNorm();
    const double extent = std::sqrt(sum / static_cast<double>(centres.size()));
    return extent > 0 && std::isfinite(extent) ? extent : 1.0;
  };
  std::vector<PoseGraphEdge> edges;
  size_t loops_used = 0;
  const auto add = [&](const EdgeAlignment& alignment, bool loop) {
    if (!alignment.ok() || alignment.graph_edge < 0) return;
    const ChunkGraphEdge& edge = graph.edges()[alignment.graph_edge];
    uint32_t parent = edge.chunk_index1, child = edge.chunk_index2;
    if (graph.chunk_ids()[parent] != alignment.parent_chunk) std::swap(parent, child);
    if (!result->world_from_chunk[parent] || !result->world_from_chunk[child] ||
        result->chunk_component[parent] != result->chunk_component[child]) {
      return;
    }
    edges.push_back({parent, child, alignment.parent_from_child, extent_of(child), 1.0});
    loops_used += loop;
  };
  for (const EdgeAlignment& alignment : tree_alignments) add(alignment, false);
  for (const EdgeAlignment& alignment : loop_alignments) add(alignment, true);
  std::vector<Sim3d> poses(num_chunks);
  std::vector<uint8_t> fixed(num_chunks, 1);
  for (uint32_t k = 0; k < num_chunks; ++k) {
    if (result->world_from_chunk[k]) poses[k] = *result->world_from_chunk[k];
  }
  std::unordered_set<chunk_t> references;
  for (const ReconstructionComponent& component : result->reconstruction.components) {
    references.insert(component.reference_chunk);
  }
  for (uint32_t k = 0; k < num_chunks; ++k) {
    fixed[k] = !result->world_from_chunk[k] || references.count(graph.chunk_ids()[k]) > 0;
  }
  PoseGraphSummary summary = RefinePoseGraph(edges, fixed, &poses, options_.pose_graph);
  for (uint32_t k = 0; k < num_chunks; ++k) {
    if (result->world_from_chunk[k]) result->world_from_chunk[k] = poses[k];
  }
  LogInfo("pose graph: {} chunks, {} edges ({} loop edges), cost {:.4g} -> {:.4g} in {} iterations", num_chunks,
          summary.edges, loops_used, summary.initial_cost, summary.final_cost, summary.iterations);
  result->loop_alignments = std::move(loop_alignments);
  result->pose_graph = summary;
}

AssemblyResult ChunkAssembler::Compose(const std::vector<Chunk>& chunks, const ChunkGraph& graph,
                                       const AlignmentForest& forest,
                                       const std::vector<ChunkPrediction>& predictions,
                                       std::vector<EdgeAlignment> alignments,
                                       std::vector<EdgeAlignment> loop_alignments) const {
  const size_t num_chunks = graph.NumChunks();
  G3AR_CHECK_ARG(chunks.size() == num_chunks && forest.parent.size() == num_chunks,
                 "assembler: {} chunks, a chunk graph of {} and a forest of {} do not match",
                 chunks.size(), num_chunks, forest.parent.size());
  std::unordered_map<chunk_t, const ChunkPrediction*> by_id;
  for (const ChunkPrediction& prediction : predictions) {
    G3AR_CHECK_ARG(by_id.emplace(prediction.chunk_id, &prediction).second,
                   "assembler: two predictions for chunk {}", prediction.chunk_id);
  }
  std::vector<const ChunkPrediction*> prediction_of(num_chunks, nullptr);
  AssemblyResult result;
  {
    std::unordered_map<chunk_t, uint32_t> known;
    for (uint32_t k = 0; k < num_chunks; ++k) known.emplace(chunks[k].chunk_id, k);
    for (const ChunkPrediction& prediction : predictions) {
      if (known.count(prediction.chunk_id) == 0) {
        LogWarning("prediction for chunk {} ignored: no such chunk in the plan", prediction.chunk_id);
      }
    }
  }
  for (uint32_t k = 0; k < num_chunks; ++k) {
    G3AR_CHECK_ARG(chunks[k].chunk_id == graph.chunk_ids()[k],
                   "assembler: chunk {} is at position {} but the chunk graph has chunk {} there",
                   chunks[k].chunk_id, k, graph.chunk_ids()[k]);
    const auto it = by_id.find(chunks[k].chunk_id);
    if (it != by_id.end()) {
      prediction_of[k] = it->second;
    } else {
      result.missing_chunks.push_back(chunks[k].chunk_id);
    }
  }
  std::vector<const EdgeAlignment*> alignment_of(num_chunks, nullptr);
  for (const EdgeAlignment& alignment : alignments) {
    G3AR_CHECK_ARG(alignment.graph_edge >= 0 &&
                       static_cast<size_t>(alignment.graph_edge) < graph.edges().size(),
                   "assembler: alignment of chunks {} -> {} names no chunk-graph edge",
                   alignment.child_chunk, alignment.parent_chunk);
    const ChunkGraphEdge& edge = graph.edges()[alignment.graph_edge];
    for (uint32_t end : {edge.chunk_index1, edge.chunk_index2}) {
      if (forest.parent_edge[end] == alignment.graph_edge) alignment_of[end] = &alignment;
    }
  }

  // Compose along the trees; a chunk whose edge failed starts a component of its own.
  result.world_from_chunk.assign(num_chunks, std::nullopt);
  result.chunk_component.assign(num_chunks, -1);
  Reconstruction& reconstruction = result.reconstruction;
  for (uint32_t chunk : forest.order) {
    if (prediction_of[chunk] == nullptr) continue;
    const int parent = forest.parent[chunk];
    const EdgeAlignment* alignment = alignment_of[chunk];
    if (parent >= 0) {
      G3AR_CHECK_ARG(alignment != nullptr, "assembler: no alignment given for chunk {} -> {}",
                     chunks[chunk].chunk_id, chunks[parent].chunk_id);
    }
    if (parent >= 0 && alignment->ok() && result.world_from_chunk[parent].has_value()) {
      result.world_from_chunk[chunk] = *result.world_from_chunk[parent] * alignment->parent_from_child;
      result.chunk_component[chunk] = result.chunk_component[parent];
    } else {
      if (parent >= 0) {
        LogWarning("chunk {} not aligned to chunk {} ({}: {}); it starts a separate component",
                   chunks[chunk].chunk_id, chunks[parent].chunk_id,
                   AlignmentStatusName(alignment->status), alignment->message);
      }
      result.world_from_chunk[chunk] = Sim3d();
      result.chunk_component[chunk] = static_cast<int>(reconstruction.components.size());
      ReconstructionComponent component;
      component.reference_chunk = chunks[chunk].chunk_id;
      reconstruction.components.push_back(component);
    }
    reconstruction.components[result.chunk_component[chunk]].chunks.push_back(
        chunks[chunk].chunk_id);
  }

  if (options_.pose_graph.enabled) RefineChunkPoses(graph, alignments, std::move(loop_alignments), prediction_of, &result);

  // Cameras: from the core chunk, else from another chunk that placed the image.
  std::unordered_map<image_t, std::vector<uint32_t>> candidates;
  for (uint32_t k = 0; k < num_chunks; ++k) {
    for (image_t image : chunks[k].core_images) candidates[image].push_back(k);
  }
  for (uint32_t k = 0; k < num_chunks; ++k) {
    for (image_t image : chunks[k].members) {
      auto& list = candidates[image];
      if (list.empty() || list.front() != k) list.push_back(k);
    }
  }
  std::vector<image_t> image_ids;
  image_ids.reserve(candidates.size());
  for (const auto& entry : candidates) image_ids.push_back(entry.first);
  std::sort(image_ids.begin(), image_ids.end());

  reconstruction.images.reserve(image_ids.size());
  for (image_t image_id : image_ids) {
    const std::vector<uint32_t>& list = candidates[image_id];
    bool placed = false;
    for (size_t rank = 0; rank < list.size() && !placed; ++rank) {
      const uint32_t k = list[rank];
      if (!result.world_from_chunk[k].has_value()) continue;
      const ImagePrediction* prediction = prediction_of[k]->FindImage(image_id);
      if (prediction == nullptr || !prediction->registered) continue;
      const ChunkPrediction& chunk_prediction = *prediction_of[k];
      RegisteredImage image;
      image.image_id = image_id;
      image.source_chunk = chunks[k].chunk_id;
      image.component = static_cast<uint32_t>(result.chunk_component[k]);
      image.cam_from_world =
          result.world_from_chunk[k]->TransformCameraPose(prediction->cam_from_chunk);
      const ModelToOriginal& map = prediction->to_original;
      image.camera.camera_id = image_id;
      image.camera.convention = chunk_prediction.pixel_convention;
      image.camera.width = map.original_width > 0
                               ? map.original_width
                               : static_cast<int>(std::lround(chunk_prediction.width * map.scale_x));
      image.camera.height =
          map.original_height > 0 ? map.original_height
                                  : static_cast<int>(std::lround(chunk_prediction.height * map.scale_y));
      image.camera.fx = prediction->K(0, 0) * map.scale_x;
      image.camera.fy = prediction->K(1, 1) * map.scale_y;
      image.camera.cx = prediction->K(0, 2) * map.scale_x + map.offset_x;
      image.camera.cy = prediction->K(1, 2) * map.scale_y + map.offset_y;
      reconstruction.images.push_back(image);
      reconstruction.components[image.component].num_images += 1;
      if (rank > 0) ++result.images_from_fallback_chunk;
      placed = true;
    }
    if (!placed) result.unplaced_images.push_back(image_id);
  }
  if (!result.unplaced_images.empty()) {
    LogWarning("{} images could not be placed (no registered prediction in any aligned chunk)",
               result.unplaced_images.size());
  }

  if (options_.merge_points) {
    for (uint32_t k = 0; k < num_chunks; ++k) {
      if (prediction_of[k] != nullptr && result.world_from_chunk[k].has_value()) {
        AppendPoints(&reconstruction, *prediction_of[k], *result.world_from_chunk[k], options_.point_stride);
      }
    }
  }
  result.alignments = std::move(alignments);
  return result;
}

void ChunkAssembler::AppendPoints(Reconstruction* reconstruction, const ChunkPrediction& prediction,
                                  const Sim3d& world_from_chunk, int stride, const SparseColor& sparse_color) const {
  G3AR_CHECK_ARG(stride >= 1, "AppendPoints: stride must be >= 1, got {}", stride);
  const float min_confidence = static_cast<float>(options_.min_point_confidence);
  std::vector<float> xyz, confidence;
  std::vector<uint8_t> rgb;
  std::vector<image_t> point_image;
  std::vector<uint32_t> point_component;
  std::unordered_set<uint64_t> seen_sparse;
  for (const RegisteredImage& image : reconstruction->images) {
    if (image.source_chunk != prediction.chunk_id) continue;
    const ImagePrediction* source = prediction.FindImage(image.image_id);
    if (source == nullptr || !source->registered) continue;
    const Unprojector unproject(*source);
    const auto emit = [&](const Eigen::Vector3d& in_chunk, float c, const uint8_t* color) {
      const Eigen::Vector3d world = world_from_chunk * in_chunk;
      xyz.insert(xyz.end(), {static_cast<float>(world.x()), static_cast<float>(world.y()),
                             static_cast<float>(world.z())});
      confidence.push_back(c);
      if (color != nullptr) {
        rgb.insert(rgb.end(), color, color + 3);
      } else {
        rgb.insert(rgb.end(), {0, 0, 0});
      }
      point_image.push_back(image.image_id);
      point_component.push_back(image.component);
    };
    if (source->IsDense()) {
      const bool has_color = source->colors.rows() > 0;
      for (int v = 0; v < prediction.height; v += stride) {
        for (int u = 0; u < prediction.width; u += stride) {
          if (!source->valid(v, u)) continue;
          const float c = source->confidence_normalized(v, u);
          if (c < min_confidence) continue;
          const Eigen::Index pixel = static_cast<Eigen::Index>(v) * prediction.width + u;
          emit(unproject(u, v, source->depth(v, u)), c, has_color ? source->colors.row(pixel).data() : nullptr);
        }
      }
    } else {
      // A sparse backbone's track is seen by several images of the chunk, each sample giving the
      // same triangulated point: emit it once.
      for (const KeypointSample& sample : source->keypoints) {
        if (sample.confidence < min_confidence) continue;
        const Eigen::Vector3d point = unproject(sample.u, sample.v, sample.depth);
        const Eigen::Vector3f rounded = point.cast<float>();
        uint64_t key = 1469598103934665603ull;
        for (int axis = 0; axis < 3; ++axis) {
          uint32_t bits = 0;
          std::memcpy(&bits, &rounded[axis], sizeof(bits));
          key = (key ^ bits) * 1099511628211ull;
        }
        if (!seen_sparse.insert(key).second) continue;
        std::optional<Eigen::Matrix<uint8_t, 3, 1>> color;
        if (sparse_color) color = sparse_color(image.image_id, source->to_original.Apply({sample.u, sample.v}));
        emit(point, sample.confidence, color ? color->data() : nullptr);
      }
    }
  }
  const Eigen::Index old_size = static_cast<Eigen::Index>(reconstruction->NumPoints());
  const Eigen::Index added = static_cast<Eigen::Index>(confidence.size());
  if (added == 0) return;
  reconstruction->points.conservativeResize(old_size + added, 3);
  reconstruction->colors.conservativeResize(old_size + added, 3);
  reconstruction->point_confidence.conservativeResize(old_size + added);
  reconstruction->points.bottomRows(added) =
      Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, 3, Eigen::RowMajor>>(xyz.data(), added, 3);
  reconstruction->colors.bottomRows(added) =
      Eigen::Map<const Eigen::Matrix<uint8_t, Eigen::Dynamic, 3, Eigen::RowMajor>>(rgb.data(), added, 3);
  reconstruction->point_confidence.tail(added) = Eigen::Map<const Eigen::VectorXf>(confidence.data(), added);
  reconstruction->point_image.insert(reconstruction->point_image.end(), point_image.begin(), point_image.end());
  reconstruction->point_component.insert(reconstruction->point_component.end(), point_component.begin(),
                                         point_component.end());
}

AssemblyResult ChunkAssembler::Assemble(const std::vector<Chunk>& chunks, const ChunkGraph& graph,
                                        const AlignmentForest& forest,
                                        const std::vector<ChunkPrediction>& predictions) const {
  std::vector<std::pair<chunk_t, std::string>> rejected;
  std::vector<uint8_t> usable(predictions.size(), 1);
  for (size_t k = 0; k < predictions.size(); ++k) {
    try {
      predictions[k].Check();
    } catch (const std::invalid_argument& error) {
      usable[k] = 0;
      SetAsidePrediction(predictions[k].chunk_id, error.what(), &rejected);
    }
  }
  const auto compose = [&](const std::vector<ChunkPrediction>& checked) {
    AlignmentForest tree = forest;
    std::vector<EdgeAlignment> alignments = AlignEdges(graph, tree, checked);
    InMemoryPredictions source(graph, checked);
    ReattachFailedEdges(graph, &tree, &alignments,
                        [&](const ChunkPair& pair) { return AlignChunkPairs(graph, {pair}, source).front(); });
    std::vector<EdgeAlignment> loops;
    if (options_.pose_graph.enabled) loops = AlignLoopEdges(graph, tree, checked);
    return Compose(chunks, graph, tree, checked, std::move(alignments), std::move(loops));
  };
  if (rejected.empty()) return compose(predictions);
  std::vector<ChunkPrediction> valid;
  for (size_t k = 0; k < predictions.size(); ++k) {
    if (usable[k]) valid.push_back(predictions[k]);
  }
  AssemblyResult result = compose(valid);
  result.rejected_predictions = std::move(rejected);
  return result;
}

}  // namespace g3ar
