#include "g3ar/merge/streaming_merge.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <memory>
#include <set>

#include <fmt/format.h>
#include <opencv2/imgcodecs.hpp>

#include "g3ar/backbone/backbone.h"
#include "g3ar/core/error.h"
#include "g3ar/core/logging.h"
#include "g3ar/core/progress.h"
#include "g3ar/core/threading.h"

namespace g3ar {
namespace fs = std::filesystem;
namespace {

// Colours of a sparse backbone's points from the photos (a dense backbone carries its own): each
// image is decoded once at a quarter of its size (JPEG decoders do that cheaply), the one being
// sampled kept.
ChunkAssembler::SparseColor SparseColorFromImages(const ImageCollection& images) {
  auto current = std::make_shared<std::pair<image_t, cv::Mat>>(kInvalidImageId, cv::Mat());
  return [&images, current](image_t image_id, const Eigen::Vector2d& pixel) -> std::optional<Eigen::Matrix<uint8_t, 3, 1>> {
    constexpr double kReduction = 4.0;
    if (current->first != image_id) {
      current->first = image_id;
      current->second = cv::imread(images.ImagePath(image_id).string(), cv::IMREAD_REDUCED_COLOR_4);
    }
    const cv::Mat& bgr = current->second;
    const int x = static_cast<int>(std::lround(pixel.x() / kReduction));
    const int y = static_cast<int>(std::lround(pixel.y() / kReduction));
    if (bgr.empty() || x < 0 || y < 0 || x >= bgr.cols || y >= bgr.rows) return std::nullopt;
    const cv::Vec3b value = bgr.at<cv::Vec3b>(y, x);
    return Eigen::Matrix<uint8_t, 3, 1>(value[2], value[1], value[0]);
  };
}

// The colours of the refinement's sparse points: each from its first observation, every image
// decoded once at a quarter of its size, images in parallel. Points whose pixel cannot be read
// keep zeros (unknown). Returns the points coloured.
size_t ColorSparsePoints(Reconstruction* reconstruction, const ImageCollection& images, int num_threads) {
  std::map<image_t, std::vector<size_t>> by_image;
  std::vector<SparsePoint>& points = reconstruction->sparse_points;
  for (size_t p = 0; p < points.size(); ++p) {
    if (!points[p].track.empty()) by_image[points[p].track.front().image_id].push_back(p);
  }
  const std::vector<std::pair<image_t, std::vector<size_t>>> work(by_image.begin(), by_image.end());
  std::vector<size_t> coloured(work.size(), 0);
  ParallelFor(work.size(), ResolveNumThreads(num_threads), [&](size_t w) {
    const ChunkAssembler::SparseColor sample = SparseColorFromImages(images);
    for (size_t p : work[w].second) {
      const PointObservation& observation = points[p].track.front();
      const auto color = sample(observation.image_id, observation.pixel.cast<double>());
      if (!color) continue;
      points[p].color = {(*color)[0], (*color)[1], (*color)[2]};
      ++coloured[w];
    }
  });
  size_t total = 0;
  for (size_t count : coloured) total += count;
  return total;
}

// Points the cloud would get from one image at stride 1.
size_t PointBudgetOf(const ImagePrediction& image, const ChunkPrediction& chunk) {
  return (image.IsDense() ? static_cast<size_t>(chunk.height) * chunk.width : image.keypoints.size()) +
         image.unread_samples;
}

// The chunks that take part: the planned ones (first), then the rescue chunks that have a
// prediction. A rescued image's core moves to its rescue chunk (so its pose comes from there,
// the planned chunk having not registered it); a planned chunk left without core images takes no
// part (superseded).
struct MergeChunks {
  std::vector<Chunk> chunks;
  size_t num_planned = 0;
  std::set<chunk_t> superseded;
  std::vector<chunk_t> superseded_missing;  // superseded planned chunks without a prediction
  std::vector<chunk_t> rescue_ids;
};

MergeChunks CollectChunks(const MergeInputs& inputs) {
  std::vector<Chunk> chunks = inputs.planned;
  const size_t num_planned = chunks.size();
  MergeChunks result;
  std::vector<int> core_of(inputs.images.NumImages(), -1);
  for (const Chunk& chunk : chunks) {
    for (image_t image : chunk.core_images) core_of[image] = static_cast<int>(chunk.chunk_id);
  }
  const std::set<chunk_t> available(inputs.present.begin(), inputs.present.end());
  for (Chunk rescue : inputs.rescue) {
    if (!available.count(rescue.chunk_id)) continue;
    std::vector<image_t> core;
    for (image_t image : rescue.core_images) {
      const int owner = core_of[image];
      std::vector<image_t>& owner_core = chunks[owner].core_images;
      // A planned chunk may lose its last core image (an image stranded alone in its own chunk,
      // or a one-image chunk that failed): it is then left out of the merge, and reported as
      // missing when it has no prediction. A rescue chunk keeps its core.
      if (owner_core.size() <= 1 && static_cast<size_t>(owner) >= num_planned) continue;
      owner_core.erase(std::find(owner_core.begin(), owner_core.end(), image));
      core.push_back(image);
    }
    if (core.empty()) continue;
    rescue.core_images = core;
    for (image_t image : core) core_of[image] = static_cast<int>(chunks.size());
    result.rescue_ids.push_back(rescue.chunk_id);
    chunks.push_back(std::move(rescue));
  }
  for (size_t k = 0; k < chunks.size(); ++k) {
    if (chunks[k].core_images.empty()) {
      result.superseded.insert(chunks[k].chunk_id);
      if (k < num_planned && !available.count(chunks[k].chunk_id)) {
        result.superseded_missing.push_back(chunks[k].chunk_id);
      }
      continue;
    }
    result.num_planned += k < num_planned;
    result.chunks.push_back(std::move(chunks[k]));
  }
  return result;
}

// The predictions on disk. ReadHeads checks every file without its rasters; Get reads a chunk
// with the rasters of the images it shares along the edges to align (ShareRasters), keeping the
// last three read. A prediction that turns out damaged is set aside as a whole.
class PredictionFiles : public PredictionSource {
 public:
  PredictionFiles(const ChunkGraph& graph, std::function<fs::path(chunk_t)> path_of,
                  std::vector<std::pair<chunk_t, std::string>>* rejected)
      : graph_(graph), path_of_(std::move(path_of)), rejected_(rejected), shared_(graph.NumChunks()) {}

  void ReadHeads(const std::vector<chunk_t>& present, const MergeChunks& chunks) {
    std::map<chunk_t, size_t> index_of;
    for (size_t k = 0; k < chunks.chunks.size(); ++k) index_of[chunks.chunks[k].chunk_id] = k;
    ProgressReporter progress("read predictions", present.size());
    for (chunk_t id : present) {
      if (!chunks.superseded.count(id)) ReadHead(id, index_of, chunks.chunks);
      progress.Advance();
    }
    progress.Finish();
  }

  bool Usable(chunk_t id) const { return usable_.count(id) > 0; }
  bool Has(uint32_t index) const override { return Usable(graph_.chunk_ids()[index]); }
  size_t point_budget() const { return point_budget_; }
  std::vector<ChunkPrediction>& heads() { return heads_; }

  void ShareRasters(uint32_t index, const std::vector<image_t>& images) {
    shared_[index].insert(images.begin(), images.end());
  }

  std::shared_ptr<const ChunkPrediction> Get(uint32_t index) override {
    constexpr size_t kCacheSize = 3;
    const chunk_t id = graph_.chunk_ids()[index];
    if (!Usable(id)) return nullptr;
    const auto it = cache_.find(id);
    if (it != cache_.end()) return it->second;
    std::shared_ptr<ChunkPrediction> prediction;
    try {
      prediction = std::make_shared<ChunkPrediction>(ChunkPrediction::Load(path_of_(id), shared_[index]));
    } catch (const std::exception& error) {
      SetAside(id, error.what());
      return nullptr;
    }
    if (cache_order_.size() >= kCacheSize) {
      cache_.erase(cache_order_.front());
      cache_order_.erase(cache_order_.begin());
    }
    cache_[id] = prediction;
    cache_order_.push_back(id);
    return prediction;
  }

  void ClearCache() {
    cache_.clear();
    cache_order_.clear();
  }

  // The chunks without a usable prediction, superseded planned ones included, ascending.
  std::vector<chunk_t> Missing(const MergeChunks& chunks) const {
    std::vector<chunk_t> missing;
    for (const Chunk& chunk : chunks.chunks) {
      if (!Usable(chunk.chunk_id)) missing.push_back(chunk.chunk_id);
    }
    missing.insert(missing.end(), chunks.superseded_missing.begin(), chunks.superseded_missing.end());
    std::sort(missing.begin(), missing.end());
    return missing;
  }

 private:
  void ReadHead(chunk_t id, const std::map<chunk_t, size_t>& index_of, const std::vector<Chunk>& chunks) {
    try {
      ChunkPrediction prediction = ChunkPrediction::Load(path_of_(id), std::set<image_t>());
      G3AR_CHECK_ARG(prediction.chunk_id == id, "the file holds chunk {}", prediction.chunk_id);
      const auto index = index_of.find(id);
      G3AR_CHECK_ARG(index != index_of.end(), "chunk {} is neither planned nor a rescue chunk", id);
      CheckPredictionForChunk(prediction, chunks[index->second]);
      for (const ImagePrediction& image : prediction.images) {
        if (image.registered) point_budget_ += PointBudgetOf(image, prediction);
      }
      heads_.push_back(std::move(prediction));
      usable_.insert(id);
    } catch (const std::exception& error) {
      SetAside(id, error.what());
    }
  }

  void SetAside(chunk_t id, const std::string& reason) {
    SetAsidePrediction(id, reason, rejected_);
    usable_.erase(id);
    heads_.erase(std::remove_if(heads_.begin(), heads_.end(),
                                [id](const ChunkPrediction& prediction) { return prediction.chunk_id == id; }),
                 heads_.end());
  }

  const ChunkGraph& graph_;
  std::function<fs::path(chunk_t)> path_of_;
  std::vector<std::pair<chunk_t, std::string>>* rejected_;
  std::vector<std::set<image_t>> shared_;  // per chunk index: images whose rasters alignments use
  std::set<chunk_t> usable_;
  std::vector<ChunkPrediction> heads_;  // usable predictions without rasters
  size_t point_budget_ = 0;
  std::map<chunk_t, std::shared_ptr<const ChunkPrediction>> cache_;
  std::vector<chunk_t> cache_order_;
};

// The alignment forest over the chunks with a usable prediction: the planned ones as the
// topology builds it (so the tree routes around a chunk that failed wherever the chunk graph
// still connects the others), each rescue chunk a leaf hanging from the usable planned chunk it
// shares most with (highest eta).
AlignmentForest BuildForest(const MergeChunks& merge_chunks, const ChunkGraph& chunk_graph,
                            const ProximityGraph& graph, const PredictionFiles& files,
                            AlignmentTopology topology) {
  const std::vector<Chunk>& chunks = merge_chunks.chunks;
  const size_t num_planned = merge_chunks.num_planned;
  std::vector<uint32_t> planned_usable;
  for (uint32_t k = 0; k < num_planned; ++k) {
    if (files.Usable(chunks[k].chunk_id)) planned_usable.push_back(k);
  }
  if (chunks.size() == num_planned && planned_usable.size() == num_planned) {
    return BuildAlignmentForest(chunk_graph, topology);
  }
  std::vector<Chunk> planned;
  for (uint32_t k : planned_usable) planned.push_back(chunks[k]);
  const AlignmentForest planned_forest = BuildAlignmentForest(ChunkGraph(planned, graph), topology);
  std::vector<uint32_t> edges;
  for (size_t j = 0; j < planned_usable.size(); ++j) {
    if (planned_forest.parent[j] < 0) continue;
    const uint32_t parent = planned_usable[planned_forest.parent[j]];
    const int edge = chunk_graph.FindEdge(planned_usable[j], parent);
    if (edge < 0) {
      G3AR_THROW_RUNTIME("merge: the chunk graph lacks tree edge {} - {}", chunks[planned_usable[j]].chunk_id,
                         chunks[parent].chunk_id);
    }
    edges.push_back(static_cast<uint32_t>(edge));
  }
  for (uint32_t k = static_cast<uint32_t>(num_planned); k < chunks.size(); ++k) {
    if (!files.Usable(chunks[k].chunk_id)) continue;
    int best = -1;
    for (uint32_t e : chunk_graph.IncidentEdges(k)) {
      const ChunkGraphEdge& edge = chunk_graph.edges()[e];
      const uint32_t other = edge.chunk_index1 == k ? edge.chunk_index2 : edge.chunk_index1;
      if (other >= num_planned || !files.Usable(chunks[other].chunk_id)) continue;
      if (best < 0 || edge.eta > chunk_graph.edges()[best].eta) best = static_cast<int>(e);
    }
    if (best >= 0) edges.push_back(static_cast<uint32_t>(best));
  }
  return RootForestAtCenters(chunk_graph, edges);
}

// Each placed chunk's points, one chunk read at a time, at the stride that keeps the cloud
// within max_points.
void AppendChunkPoints(const MergeChunks& merge_chunks, const ChunkGraph& chunk_graph, const MergeInputs& inputs,
                       const ChunkAssembler& assembler, const AssemblyResult& assembly,
                       const PredictionFiles& files, MergeResult* merge) {
  ProgressReporter progress("merge points", merge_chunks.chunks.size());
  for (uint32_t k = 0; k < merge_chunks.chunks.size(); ++k) {
    const chunk_t id = chunk_graph.chunk_ids()[k];
    if (files.Usable(id) && assembly.world_from_chunk[k].has_value()) {
      try {
        const ChunkPrediction prediction = ChunkPrediction::Load(inputs.prediction_path(id));
        assembler.AppendPoints(&merge->reconstruction, prediction, *assembly.world_from_chunk[k],
                               merge->point_stride, SparseColorFromImages(inputs.images));
      } catch (const std::exception& error) {
        // Its cameras are placed (their fields and the shared rasters were sound); its points
        // are left out, and said so.
        merge->rejected_predictions.emplace_back(id, fmt::format("points left out: {}", error.what()));
        LogWarning("merge: points of chunk {} left out: {}", id, error.what());
      }
    }
    progress.Advance();
  }
  progress.Finish();
}

}  // namespace

void MergeStageOptions::Check() const {
  assembler.Check();
  georeference_options.Check();
  refine.Check();
  G3AR_CHECK_ARG(max_points >= 1, "merge.max_points must be >= 1");
}

uint32_t MergeResult::LargestComponent() const {
  uint32_t best = 0;
  for (uint32_t c = 0; c < reconstruction.components.size(); ++c) {
    if (reconstruction.components[c].num_images > reconstruction.components[best].num_images) best = c;
  }
  return best;
}

MergeResult MergePredictions(const MergeInputs& inputs, const MergeStageOptions& options) {
  options.Check();
  MergeResult merge;
  merge.num_images = inputs.images.NumImages();
  const MergeChunks chunks = CollectChunks(inputs);
  merge.rescue_chunks = chunks.rescue_ids;
  const ChunkGraph chunk_graph(chunks.chunks, inputs.graph);

  // Pass 1: every prediction's head, checked.
  PredictionFiles files(chunk_graph, inputs.prediction_path, &merge.rejected_predictions);
  files.ReadHeads(inputs.present, chunks);
  const std::vector<chunk_t> missing = files.Missing(chunks);
  if (!missing.empty()) {
    LogWarning("merge: {} of {} chunks have no usable prediction ({}); their images are placed only where "
               "other chunks hold them", missing.size(), chunks.chunks.size() + chunks.superseded_missing.size(),
               fmt::join(missing, ","));
  }
  AlignmentForest forest = BuildForest(chunks, chunk_graph, inputs.graph, files, options.topology);

  // Pass 2: the tree edges' alignments, then (pose graph) the other adjacent pairs in a tree.
  const ChunkAssembler assembler(options.assembler);
  const std::vector<ChunkPair> tree_pairs = ChunkAssembler::TreePairs(forest);
  std::vector<ChunkPair> pairs = tree_pairs;
  if (options.assembler.pose_graph.enabled) {
    const std::vector<ChunkPair> loops = ChunkAssembler::LoopPairs(chunk_graph, forest);
    pairs.insert(pairs.end(), loops.begin(), loops.end());
  }
  for (const ChunkPair& pair : pairs) {
    const std::vector<image_t>& shared = chunk_graph.edges()[pair.graph_edge].shared_images;
    files.ShareRasters(pair.parent_index, shared);
    files.ShareRasters(pair.child_index, shared);
  }
  std::vector<EdgeAlignment> alignments = assembler.AlignChunkPairs(chunk_graph, pairs, files);
  files.ClearCache();
  std::vector<EdgeAlignment> loop_alignments(std::make_move_iterator(alignments.begin() + tree_pairs.size()),
                                             std::make_move_iterator(alignments.end()));
  alignments.resize(tree_pairs.size());
  // A failed tree edge: the failed chunk's next best edges (G3AR's tree only; the baselines keep
  // their chains as those methods do).
  if (options.topology == AlignmentTopology::kMaximumSpanningTree &&
      assembler.ReattachFailedEdges(chunk_graph, &forest, &alignments, [&](const ChunkPair& pair) {
        const std::vector<image_t>& shared = chunk_graph.edges()[pair.graph_edge].shared_images;
        files.ShareRasters(pair.parent_index, shared);
        files.ShareRasters(pair.child_index, shared);
        files.ClearCache();  // read again with those rasters
        EdgeAlignment alignment = assembler.AlignChunkPairs(chunk_graph, {pair}, files).front();
        files.ClearCache();
        return alignment;
      }) > 0) {
    // An edge now in the tree is no loop edge.
    std::set<int> tree_edges(forest.parent_edge.begin(), forest.parent_edge.end());
    loop_alignments.erase(std::remove_if(loop_alignments.begin(), loop_alignments.end(),
                                         [&](const EdgeAlignment& a) { return tree_edges.count(a.graph_edge) > 0; }),
                          loop_alignments.end());
  }

  // Pass 3: cameras along the trees, then each placed chunk's points.
  ChunkAssemblerOptions compose_options = options.assembler;
  compose_options.merge_points = false;
  AssemblyResult assembly = ChunkAssembler(compose_options)
                                .Compose(chunks.chunks, chunk_graph, forest, files.heads(), std::move(alignments),
                                         std::move(loop_alignments));
  files.heads().clear();
  merge.reconstruction = std::move(assembly.reconstruction);
  merge.alignments = std::move(assembly.alignments);
  merge.loop_alignments = std::move(assembly.loop_alignments);
  merge.pose_graph = assembly.pose_graph;
  merge.unplaced_images = std::move(assembly.unplaced_images);
  int stride = options.assembler.point_stride;
  while (files.point_budget() / (static_cast<size_t>(stride) * stride) > options.max_points) ++stride;
  merge.point_stride = stride;
  if (options.assembler.merge_points) {
    AppendChunkPoints(chunks, chunk_graph, inputs, assembler, assembly, files, &merge);
  }
  if (options.georeference) {
    merge.georeference = Georeference(&merge.reconstruction, inputs.images, options.georeference_options);
  }
  // In the georeferenced frame, with the GPS positions as priors on the georeferenced components'
  // centres (the others keep their gauge where it is).
  if (options.refine.mode != RefineMode::kNone && inputs.matches != nullptr && inputs.keypoints) {
    PositionPriors priors;
    if (!merge.georeference.empty()) priors.positions = GpsEnuPositions(inputs.images);
    for (const GeoreferenceResult& result : merge.georeference) priors.components.push_back(result.component);
    merge.refinement = RefineReconstruction(&merge.reconstruction, inputs.images, *inputs.matches, inputs.keypoints,
                                            options.refine, priors, inputs.features);
    const size_t coloured = ColorSparsePoints(&merge.reconstruction, inputs.images, options.refine.num_threads);
    if (coloured < merge.reconstruction.sparse_points.size()) {
      LogWarning("merge: {} of {} sparse points have no colour (their image could not be read)",
                 merge.reconstruction.sparse_points.size() - coloured, merge.reconstruction.sparse_points.size());
    }
    for (image_t id : merge.refinement->registered_images) {
      merge.unplaced_images.erase(std::remove(merge.unplaced_images.begin(), merge.unplaced_images.end(), id),
                                  merge.unplaced_images.end());
    }
  }
  merge.missing_chunks = files.Missing(chunks);
  return merge;
}

}  // namespace g3ar
