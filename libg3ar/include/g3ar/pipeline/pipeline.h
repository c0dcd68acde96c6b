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
#include "g3ar/backbone/backbone_registry.h"
#include "g3ar/backbone/chunk_scheduler.h"
#include "g3ar/backbone/inference_executor.h"
#include "g3ar/chunking/chunker.h"
#include "g3ar/core/image_collection.h"
#include "g3ar/eval/ground_truth.h"
#include "g3ar/features/feature_store.h"
#include "g3ar/features/sift_matcher.h"
#include "g3ar/graph/graph_builder.h"
#include "g3ar/graph/graph_shards.h"
#include "g3ar/io/exports.h"
#include "g3ar/merge/streaming_merge.h"
#include "g3ar/pipeline/pipeline_options.h"
#include "g3ar/pipeline/workspace.h"

namespace g3ar {

// Registers the backbones every pipeline offers beyond backbone/'s `classical`: `simulated`
// (synth/). Pipeline's constructor calls it (once per process; it would replace a `simulated`
// registered before).
void RegisterBuiltinBackbones();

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
  std::vector<chunk_t> rescue_chunks;   // of the current inference (chunking/rescue.h)
  size_t rescue_images = 0;             // images those chunks were planned for
  double seconds = 0;
};

class Pipeline {
 public:
  // Binds `workspace` to `dataset` with `options` (written to workspace.json); stages already in
  // the workspace are reused where they still match. Every call that writes the workspace (this
  // one, a stage that is not reused, Infer, Forget, Export, Evaluate, WriteSummary) holds its
  // lock while it runs (WorkspaceLock: std::runtime_error when another process writes it); Open
  // and the stages that are reused read without it.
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
  // Runs later graph builds (Graph(), Run()) on `executor` (graph/graph_executor.h: a cluster's,
  // Python's RayGraphExecutor); null: this process's threads. Not owned. The result is the same.
  void UseGraphExecutor(GraphExecutor* executor);
  // The graph stage by a batch system's array jobs (graph/graph_shards.h, docs/distributed.md).
  // GraphShard does shard I/N's part of the first step not complete and returns what it did; it
  // takes no workspace lock and writes only its shard's file (and the features of its images),
  // so N of them run at once on any machines sharing the workspace; it needs the images stage
  // recorded (a gather does that). GatherGraphShards builds and saves the graph when every step is
  // complete, else throws GraphShardsPending naming the step and the shards missing.
  std::string GraphShard(const struct GraphShard& shard);
  const GraphBuildResult& GatherGraphShards();
  // What the graph stage's tasks need (graph/graph_executor.h): this workspace's images, feature
  // store and matcher, and its verification options; valid while the Pipeline lives.
  GraphTasks TasksForGraph();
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
  // Forgets the predictions of planned chunks `chunk_ids` only (`g3ar infer --chunks 2 --redo`),
  // so the next Infer predicts them again and the others are kept. Throws std::invalid_argument,
  // and forgets nothing, when an id is not a planned chunk.
  void ForgetPredictions(const std::vector<chunk_t>& chunk_ids);

  // Backbones to predict with instead of building them from options.backbone.spec (Python
  // classes); one per worker, not owned, used by later Infer calls.
  void UseBackbones(std::vector<Backbone*> backbones);
  // Runs later inference (Infer, Run) on `executor` (backbone/inference_executor.h: Python's
  // RayInferenceExecutor) instead of this process's backbones; null: here. Not owned. The
  // predictions and their records are those a local run writes.
  void UseInferenceExecutor(InferenceExecutor* executor);
  // A worker's task (an InferenceExecutor's, on a Pipeline::Open of the workspace): predicts
  // `chunk` with the first of UseBackbones' backbones, else one built from options.backbone (kept
  // for the next call), checks the prediction against the chunk and saves it to `path`. Takes no
  // workspace lock and writes nothing else, so workers on many machines predict at once while the
  // driver's Infer holds the lock. Throws std::invalid_argument on a chunk that names images the
  // workspace does not have; whatever the backbone throws passes through (the executor retries).
  InferenceOutcome PredictChunkTo(const Chunk& chunk, const std::filesystem::path& path);
  // Set from another thread (a Ctrl-C handler): inference starts no further chunk.
  void SetCancelFlag(const std::atomic<bool>* cancel) { cancel_ = cancel; }
  bool Cancelled() const { return cancel_ != nullptr && cancel_->load(); }

  // Writes the merged reconstruction (`component`, default the largest) in `format` to `out`
  // (a folder for COLMAP, a file otherwise) and returns the path written. `crs`: "enu" (the
  // component's frame), "utm" or "EPSG:<code>" (io/crs.h; the component must be georeferenced);
  // empty: utm for LAS, enu otherwise. A georeferenced component also gets
  // exports/georeference.json (its ENU origin, datum, UTM zone and utm_from_world; docs/formats.md).
  std::filesystem::path Export(ExportFormat format, const std::filesystem::path& out,
                               std::optional<uint32_t> component = std::nullopt,
                               const PointExportOptions& points = {}, const std::string& crs = "");
  // Evaluates the merge against `gt_folder` and writes the metrics to `metrics_path` (default:
  // eval/metrics.json). A read-only workspace is evaluated all the same: without a
  // `metrics_path` the metrics are then not written, which a warning says.
  EvaluationResult Evaluate(const std::filesystem::path& gt_folder, const std::filesystem::path& metrics_path = {});

  // The stages run or loaded by this object, in order (the summary's rows).
  const std::vector<StageRun>& stage_runs() const { return stage_runs_; }
  // Writes summary.json (stages, counts) and returns it as JSON text.
  std::string WriteSummary() const;

 private:
  struct State;
  // `bind`: write workspace.json (the public constructor), or not (Open).
  Pipeline(std::filesystem::path workspace, std::filesystem::path dataset, PipelineOptions options, bool bind);
  // The workspace's lock (WorkspaceLock), for the call that writes; shared with the calls of this
  // process that hold it already (the command line holds it for the whole command).
  std::shared_ptr<WorkspaceLock> LockForWriting() const;
  std::string GraphFingerprint();  // of the graph stage's inputs and options
  GraphBuilderOptions GraphOptions() const;  // options.graph, its threads -1 resolved to options.num_threads
  std::filesystem::path GraphShardsFolder() const;  // graph/shards
  // Adds this call's row for `stage` (stage_runs()).
  void RecordStage(Stage stage, bool reused, double seconds);
  std::string InferFingerprint();
  // The SIFT matcher and the workspace's feature store, made on first use.
  FeatureStore& Features();
  // retrieval.method's retriever over the workspace's feature store (nullptr for 'none').
  std::unique_ptr<Retriever> MakeRetriever();
  ChunkPlan ComputePlan();
  // Predicts those of `chunks` without a valid prediction for `fingerprint`, saving each as it
  // finishes; adds to `summary`. `devices` are made on first need.
  void PredictChunks(const std::vector<Chunk>& chunks, const std::string& fingerprint,
                     std::vector<std::unique_ptr<Backbone>>* owned, std::vector<Backbone*>* devices,
                     InferenceSummary* summary);
  // PredictChunks' route through UseInferenceExecutor's executor, for the chunks in `todo`.
  void PredictChunksElsewhere(const std::vector<Chunk>& todo, const std::string& fingerprint,
                              InferenceSummary* summary);
  // The backbones of options.backbone, `count` of them (the classical one reads the graph).
  std::vector<std::unique_ptr<Backbone>> BuildBackbones(size_t count);
  // The rescue chunks of the inference `fingerprint`: those recorded, else planned now for the
  // images no planned chunk's prediction registered.
  std::vector<Chunk> RescueChunks(const std::string& fingerprint);
  // Runs `load` (a reused stage's files); false, with a warning naming `what`, when they are
  // damaged, so the stage is computed again instead of failing every later run.
  bool LoadOrReport(Stage stage, const std::filesystem::path& what, const std::function<void()>& load);
  // Moves the predictions the merge could not use whole to chunk_NNNNN.g3p.damaged and forgets
  // their sidecars, so the next inference predicts them again instead of keeping them out.
  void SetAsideRejectedPredictions(const std::vector<std::pair<chunk_t, std::string>>& rejected);
  // Per image: 1 when a planned chunk's prediction for `fingerprint` registered it.
  std::vector<uint8_t> RegisteredByPlan(const std::string& fingerprint);

  Workspace workspace_;
  std::filesystem::path dataset_;
  PipelineOptions options_;
  const std::atomic<bool>* cancel_ = nullptr;
  std::vector<Backbone*> external_backbones_;
  InferenceExecutor* inference_executor_ = nullptr;         // UseInferenceExecutor's (not owned)
  std::vector<std::unique_ptr<Backbone>> worker_backbone_;  // PredictChunkTo's, built on first use
  std::vector<StageRun> stage_runs_;
  std::unique_ptr<State> state_;
};

}  // namespace g3ar
