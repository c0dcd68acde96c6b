// The pipeline: ImageCollection -> features -> proximity graph -> chunk plan -> chunk
// predictions -> alignment -> Reconstruction -> exports, each stage reading the previous one's
// result from the workspace (workspace.h) and writing its own there.
//
//   Pipeline pipeline("ws", "data/small", PipelineOptions::Preset("paper"));
//   pipeline.Run();                                  // every stage; unchanged ones are reused
//   const Reconstruction& model = pipeline.Merge().reconstruction;
//
// A stage is reused when the fingerprint of its inputs and options matches the one in its
// stage.json; Run(Stage::kInfer) redoes inference and what follows. Inference streams each
// chunk's prediction to disk as it finishes, so an interrupted run resumes with the chunks that
// are missing, and Infer({3, 7, 8, 9}) predicts a subset (other machines can take part); the
// merge uses whatever predictions are present and reports the missing ones.
#pragma once

#include <atomic>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "g3ar/backbone/backbone.h"
#include "g3ar/backbone/chunk_scheduler.h"
#include "g3ar/chunking/chunker.h"
#include "g3ar/core/image_collection.h"
#include "g3ar/core/reconstruction.h"
#include "g3ar/eval/metrics.h"
#include "g3ar/features/feature_store.h"
#include "g3ar/graph/graph_builder.h"
#include "g3ar/io/georeference.h"
#include "g3ar/merge/chunk_assembler.h"
#include "g3ar/pipeline/pipeline_options.h"
#include "g3ar/pipeline/workspace.h"

namespace g3ar {

// What a backbone factory gets to build one backbone instance (one per worker).
struct BackboneContext {
  const PipelineOptions& options;
  const std::filesystem::path& dataset;
  const ImageCollection& images;
  const FeatureStore& features;
  const Matcher& matcher;
  const GraphBuildResult& graph;
  size_t worker = 0;
};
using BackboneFactory = std::function<std::unique_ptr<Backbone>(const std::string& argument,
                                                                const BackboneContext& context)>;
// Makes `kind` a backbone spec ("kind" or "kind:argument"); classical and simulated are built in,
// torchscript is registered by the g3ar_torch library (RegisterTorchScriptBackbone), python by
// the bindings. A kind registered twice is replaced.
void RegisterBackbone(const std::string& kind, BackboneFactory factory);
std::vector<std::string> RegisteredBackbones();

// One stage of one Pipeline call.
struct StageRun {
  Stage stage = Stage::kImages;
  bool reused = false;        // the workspace's result was valid
  double seconds = 0;         // this call (loading, when reused)
  double recorded_seconds = 0;  // of the run that produced the result
  size_t peak_rss_bytes = 0;  // the process's peak resident memory at the stage's end
};

struct InferenceSummary {
  size_t planned = 0;    // chunks in the plan
  size_t requested = 0;  // chunks this call was asked for
  size_t reused = 0;     // of those, already predicted (skipped)
  size_t inferred = 0;   // predicted by this call
  std::vector<chunk_t> failed;     // failed after the scheduler's attempts (see records)
  std::vector<chunk_t> cancelled;  // not started: the run was cancelled
  std::vector<chunk_t> missing;    // planned chunks still without a prediction
  std::vector<ChunkRunRecord> records;  // this call's chunks
  std::vector<chunk_t> rescue_chunks;   // of the current inference (PlanRescueChunks)
  size_t rescue_images = 0;             // images those chunks were planned for
  double seconds = 0;
};

// The merge stage's result (merge/reconstruction.g3r and merge/merge.json).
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
  int point_stride = 0;                   // the stride the cloud was merged with
  size_t num_images = 0;                  // in the collection
  // The component with the most images (exports default to it).
  uint32_t LargestComponent() const;
};

enum class ExportFormat { kColmapText, kColmapBinary, kPly, kNerfstudio };
const char* ExportFormatName(ExportFormat format);  // colmap-text | colmap-binary | ply | nerfstudio
ExportFormat ExportFormatFromName(const std::string& name);

struct PointExportOptions {
  float min_confidence = 0.0f;  // normalised confidence a point needs
  double voxel_size = 0.0;      // world units (metres when georeferenced); 0: every point
};

// Rescue chunks for the images no prediction registered (`registered[image]` is 0): the groups of
// such images that graph edges connect, each with up to `anchors_per_image` registered images per
// image (its strongest graph edges, then its strongest sub-threshold pairs in graph.attempts, then
// the nearest by GPS), members in that order (the group's images first), at most `chunk_budget`
// per chunk (bigger groups are split); ids from `first_id`. An image without any anchor is left
// out (nothing could place it). Cores are the group's images. Then up to `context` more members:
// registered graph neighbours of the anchors, strongest edges first (within the budget).
std::vector<Chunk> PlanRescueChunks(const ImageCollection& images, const GraphBuildResult& graph,
                                    const std::vector<uint8_t>& registered, int anchors_per_image,
                                    int chunk_budget, chunk_t first_id, int context = 0);

// Evaluation against a ground-truth folder (a COLMAP text model, optionally points.ply).
struct EvaluationResult {
  PoseEvaluation poses;
  std::optional<ChamferDistance> chamfer;  // when the ground truth has points.ply
  double extent = 0;        // diagonal of the bounding box of the reference camera centres
  double ate_relative = 0;  // ate_rmse / extent
  size_t reference_unmatched = 0;  // ground-truth images not in the collection
};
// Reads `gt_folder` (cameras.txt, images.txt, optional points.ply) and compares `reconstruction`
// with it; images are matched by name. Writes nothing.
EvaluationResult EvaluateAgainstGroundTruth(const Reconstruction& reconstruction, const ImageCollection& images,
                                            const std::filesystem::path& gt_folder);

class Pipeline {
 public:
  // Binds `workspace` to `dataset` with `options` (written to workspace.json); stages already in
  // the workspace are reused where they still match.
  Pipeline(std::filesystem::path workspace, std::filesystem::path dataset, PipelineOptions options);
  // Opens a workspace a previous run bound (dataset and options from its workspace.json).
  static Pipeline Open(std::filesystem::path workspace);
  ~Pipeline();
  Pipeline(Pipeline&&) noexcept;
  Pipeline& operator=(Pipeline&&) noexcept;

  const PipelineOptions& options() const { return options_; }
  const Workspace& workspace() const { return workspace_; }
  const std::filesystem::path& dataset() const { return dataset_; }

  // The stages, each computed or loaded once per Pipeline object.
  const ImageCollection& Images();
  const GraphBuildResult& Graph();
  const ChunkPlan& Plan();
  // Predicts the requested chunks (all planned ones when empty) that have no valid prediction
  // yet. Throws on an unknown chunk id.
  InferenceSummary Infer(const std::vector<chunk_t>& chunk_ids = {});
  // Chunks whose saved prediction belongs to the current plan and backbone, ascending.
  std::vector<chunk_t> PredictedChunks();
  const MergeResult& Merge();

  // Every stage in order; `from` forgets that stage's result and those after it first. Stops
  // after inference when it was cancelled (the merge would miss chunks that are coming).
  std::vector<StageRun> Run(std::optional<Stage> from = std::nullopt);
  // Forgets `stage`'s result and those of the stages after it.
  void Forget(Stage stage);

  // Backbones to predict with instead of building them from options.backbone.spec (Python
  // classes); one per worker, not owned, used by later Infer calls.
  void UseBackbones(std::vector<Backbone*> backbones);
  // Set from another thread (a Ctrl-C handler): inference starts no further chunk.
  void SetCancelFlag(const std::atomic<bool>* cancel) { cancel_ = cancel; }
  bool Cancelled() const { return cancel_ != nullptr && cancel_->load(); }

  // Writes the merged reconstruction (`component`, default the largest) in `format` to `out`
  // (a folder for COLMAP, a file otherwise) and returns the path written.
  std::filesystem::path Export(ExportFormat format, const std::filesystem::path& out,
                               std::optional<uint32_t> component = std::nullopt,
                               const PointExportOptions& points = {});
  // Evaluates the merge against `gt_folder` and writes eval/metrics.json.
  EvaluationResult Evaluate(const std::filesystem::path& gt_folder);

  // The stages run or loaded by this object, in order (the summary's rows).
  const std::vector<StageRun>& stage_runs() const { return stage_runs_; }
  // Writes summary.json (stages, counts) and returns it as JSON text.
  std::string WriteSummary() const;

 private:
  struct State;
  std::string StageFingerprint(Stage stage);
  void RecordStage(Stage stage, bool reused, double seconds);
  std::string InferFingerprint();
  std::vector<std::unique_ptr<Backbone>> MakeBackbones(size_t count);
  // retrieval.method's retriever over the workspace's feature store (nullptr for 'none').
  std::unique_ptr<Retriever> MakeRetriever();
  // The rescue chunks recorded for `fingerprint` (predictions/rescue.json), if any.
  std::optional<std::vector<Chunk>> RescueChunks(const std::string& fingerprint) const;

  Workspace workspace_;
  std::filesystem::path dataset_;
  PipelineOptions options_;
  const std::atomic<bool>* cancel_ = nullptr;
  std::vector<Backbone*> external_backbones_;
  std::vector<StageRun> stage_runs_;
  std::unique_ptr<State> state_;
};

}  // namespace g3ar
