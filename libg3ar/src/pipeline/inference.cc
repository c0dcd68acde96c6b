// Pipeline::Infer: the planned chunks, then the rescue chunks, predicted by the backbones of
// options.backbone (or the ones UseBackbones gave), or by UseInferenceExecutor's executor on other
// machines (PredictChunkTo is its workers' task), each prediction saved as it finishes.
#include <algorithm>
#include <chrono>
#include <mutex>
#include <set>

#include <fmt/format.h>

#include "g3ar/chunking/rescue.h"
#include "g3ar/core/error.h"
#include "g3ar/core/logging.h"
#include "g3ar/core/threading.h"
#include "g3ar/pipeline/pipeline.h"
#include "g3ar/synth/simulated_backbone.h"
#include "g3ar/core/stopwatch.h"

namespace g3ar {

void RegisterBuiltinBackbones() {
  static std::once_flag once;
  std::call_once(once, [] { RegisterSimulatedBackbone(); });
}

void Pipeline::UseBackbones(std::vector<Backbone*> backbones) {
  for (const Backbone* backbone : backbones) G3AR_CHECK_ARG(backbone != nullptr, "UseBackbones: null backbone");
  external_backbones_ = std::move(backbones);
}

void Pipeline::PredictChunks(const std::vector<Chunk>& chunks, const std::string& fingerprint,
                             std::vector<std::unique_ptr<Backbone>>* owned, std::vector<Backbone*>* devices,
                             InferenceSummary* summary) {
  const std::vector<chunk_t> present = workspace_.PredictedChunks(fingerprint);
  const std::set<chunk_t> done(present.begin(), present.end());
  std::vector<Chunk> todo;
  for (const Chunk& chunk : chunks) {
    if (done.count(chunk.chunk_id)) {
      ++summary->reused;
    } else {
      todo.push_back(chunk);
    }
  }
  if (todo.empty()) return;
  if (inference_executor_ != nullptr) {
    PredictChunksElsewhere(todo, fingerprint, summary);
    return;
  }
  if (devices->empty()) {
    const int workers = options_.backbone.num_workers == -1 ? ResolveNumThreads(options_.num_threads)
                                                            : options_.backbone.num_workers;
    *owned = BuildBackbones(std::min<size_t>(static_cast<size_t>(workers), todo.size()));
    for (const auto& backbone : *owned) devices->push_back(backbone.get());
  }
  LogInfo("infer: {} chunks with {} on {} worker(s); {} already predicted", todo.size(), devices->front()->Name(),
          devices->size(), summary->reused);
  const ChunkScheduler scheduler(*devices, options_.backbone.scheduler);
  const std::string backbone_name = devices->front()->Name();
  const auto save = [&](const ChunkPrediction& prediction) {
    prediction.Save(workspace_.PredictionPath(prediction.chunk_id));
    PredictionRecord record;
    record.fingerprint = fingerprint;
    record.backbone = prediction.backbone.empty() ? backbone_name : prediction.backbone;
    for (const ImagePrediction& image : prediction.images) {
      if (image.registered) record.registered.push_back(image.image_id);
    }
    workspace_.WritePredictionRecord(prediction.chunk_id, record);
  };
  ChunkRunControl control;
  control.cancel = cancel_;
  control.keep_predictions = false;
  const ChunkRunResult run = scheduler.Run(Images(), todo, save, control);
  for (const ChunkRunRecord& run_record : run.records) {
    if (!run_record.succeeded) continue;
    auto record = workspace_.ReadPredictionRecord(run_record.chunk_id);
    if (!record) continue;
    record->seconds = run_record.seconds;
    record->attempts = run_record.attempts;
    record->device = run_record.device;
    workspace_.WritePredictionRecord(run_record.chunk_id, *record);
    ++summary->inferred;
  }
  summary->failed.insert(summary->failed.end(), run.failed.begin(), run.failed.end());
  summary->cancelled.insert(summary->cancelled.end(), run.cancelled.begin(), run.cancelled.end());
  summary->records.insert(summary->records.end(), run.records.begin(), run.records.end());
}

std::vector<std::unique_ptr<Backbone>> Pipeline::BuildBackbones(size_t count) {
  const GraphBuildResult& graph = Graph();  // the classical backbone and the simulated one's survey check read it
  const FeatureStore& features = Features();
  const BackboneContext context{options_.backbone, dataset_, Images(), features, features.matcher(), graph};
  return MakeBackbones(context, count);
}

void Pipeline::UseInferenceExecutor(InferenceExecutor* executor) { inference_executor_ = executor; }

InferenceOutcome Pipeline::PredictChunkTo(const Chunk& chunk, const std::filesystem::path& path) {
  chunk.Check();
  const size_t num_images = Images().NumImages();
  for (image_t image : chunk.members) {
    G3AR_CHECK_ARG(image < num_images, "chunk {}: image {} is not in the workspace ({} images)", chunk.chunk_id,
                   image, num_images);
  }
  Backbone* backbone = external_backbones_.empty() ? nullptr : external_backbones_.front();
  if (backbone == nullptr) {
    if (worker_backbone_.empty()) worker_backbone_ = BuildBackbones(1);
    backbone = worker_backbone_.front().get();
  }
  const auto start = std::chrono::steady_clock::now();
  const ChunkPrediction prediction = backbone->Predict(Images(), chunk);
  CheckPredictionForChunk(prediction, chunk);
  prediction.Save(path);
  InferenceOutcome outcome;
  outcome.record.chunk_id = chunk.chunk_id;
  outcome.record.num_images = chunk.members.size();
  outcome.record.attempts = 1;
  outcome.record.seconds = SecondsSince(start);
  outcome.record.succeeded = true;
  outcome.record.peak_rss_bytes = PeakResidentBytes();
  outcome.backbone = prediction.backbone.empty() ? backbone->Name() : prediction.backbone;
  outcome.host = HostName();
  for (const ImagePrediction& image : prediction.images) {
    if (image.registered) outcome.registered.push_back(image.image_id);
  }
  return outcome;
}

void Pipeline::PredictChunksElsewhere(const std::vector<Chunk>& todo, const std::string& fingerprint,
                                      InferenceSummary* summary) {
  LogInfo("infer: {} chunks on the inference executor; {} already predicted", todo.size(), summary->reused);
  std::vector<InferenceTask> tasks;
  for (const Chunk& chunk : todo) {
    // Forget what an earlier inference left under this chunk's name first: its sidecar would
    // otherwise vouch for the file a worker is about to replace.
    workspace_.ForgetPrediction(chunk.chunk_id);
    tasks.push_back({chunk, workspace_.PredictionPath(chunk.chunk_id)});
  }
  const std::function<bool()> cancelled = [this] { return Cancelled(); };
  const std::vector<InferenceOutcome> outcomes =
      inference_executor_->Predict(workspace_.root().string(), tasks, cancelled);
  if (outcomes.size() != tasks.size()) {
    G3AR_THROW_RUNTIME("the inference executor reported {} outcomes for {} chunks", outcomes.size(), tasks.size());
  }
  for (size_t k = 0; k < tasks.size(); ++k) {
    InferenceOutcome outcome = outcomes[k];
    ChunkRunRecord& run = outcome.record;
    const chunk_t id = tasks[k].chunk.chunk_id;
    if (run.chunk_id != id) {
      G3AR_THROW_RUNTIME("the inference executor reported chunk {} where chunk {} was asked for", run.chunk_id, id);
    }
    if (run.succeeded && !std::filesystem::is_regular_file(tasks[k].path)) {
      run.succeeded = false;  // nothing arrived where the worker said it saved the prediction
      run.error = fmt::format("no prediction at {} (is the workspace on storage every worker sees?)",
                              tasks[k].path.string());
    }
    if (run.succeeded) {
      PredictionRecord record;
      record.fingerprint = fingerprint;
      record.seconds = run.seconds;
      record.attempts = run.attempts;
      record.device = run.device;
      record.backbone = outcome.backbone;
      record.host = outcome.host;
      record.registered = outcome.registered;
      workspace_.WritePredictionRecord(id, record);
      ++summary->inferred;
    } else if (run.attempts == 0) {
      summary->cancelled.push_back(id);
    } else {
      LogWarning("chunk {} on worker {}, attempt {}: {}", id, run.device, run.attempts, run.error);
      summary->failed.push_back(id);
    }
    summary->records.push_back(run);
  }
}

std::vector<uint8_t> Pipeline::RegisteredByPlan(const std::string& fingerprint) {
  const ChunkPlan& plan = Plan();
  std::vector<uint8_t> registered(Images().NumImages(), 0);
  for (chunk_t id : workspace_.PredictedChunks(fingerprint)) {
    if (id >= plan.chunks.size()) continue;
    const auto record = workspace_.ReadPredictionRecord(id);
    for (image_t image : record->registered) {
      if (image < registered.size()) registered[image] = 1;
    }
  }
  return registered;
}

std::vector<Chunk> Pipeline::RescueChunks(const std::string& fingerprint) {
  if (std::optional<std::vector<Chunk>> recorded = workspace_.ReadRescuePlan(fingerprint)) return *recorded;
  const ChunkPlan& plan = Plan();
  std::vector<uint8_t> registered = RegisteredByPlan(fingerprint);
  const size_t stranded = UnregisterStrandedImages(plan, options_.backbone.rescue_min_component, &registered);
  if (stranded > 0) {
    LogInfo("infer: {} images are alone in proximity-graph components of fewer than {} images", stranded,
            options_.backbone.rescue_min_component);
  }
  const std::vector<Chunk> rescue =
      PlanRescueChunks(Images(), Graph(), registered, options_.backbone.rescue_anchors, options_.chunking.chunk_budget,
                       static_cast<chunk_t>(plan.chunks.size()), options_.backbone.rescue_context);
  workspace_.WriteRescuePlan(fingerprint, rescue);
  if (!rescue.empty()) {
    size_t lost = 0;
    for (const Chunk& chunk : rescue) lost += chunk.core_images.size();
    LogInfo("infer: {} images no prediction registered; {} rescue chunks with registered neighbours", lost,
            rescue.size());
  }
  return rescue;
}

InferenceSummary Pipeline::Infer(const std::vector<chunk_t>& chunk_ids) {
  const auto lock = LockForWriting();
  const ChunkPlan& plan = Plan();
  Images();
  const auto start = std::chrono::steady_clock::now();
  const std::string fingerprint = InferFingerprint();
  InferenceSummary summary;
  summary.planned = plan.chunks.size();
  std::vector<chunk_t> requested = chunk_ids;
  if (requested.empty()) {
    for (const Chunk& chunk : plan.chunks) requested.push_back(chunk.chunk_id);
  }
  std::sort(requested.begin(), requested.end());
  requested.erase(std::unique(requested.begin(), requested.end()), requested.end());
  std::vector<Chunk> requested_chunks;
  for (chunk_t id : requested) {
    G3AR_CHECK_ARG(id < plan.chunks.size(), "chunk {} does not exist: the plan has chunks 0-{}", id,
                   plan.chunks.size() - 1);
    requested_chunks.push_back(plan.chunks[id]);
  }
  summary.requested = requested.size();
  std::vector<std::unique_ptr<Backbone>> owned;
  std::vector<Backbone*> devices = external_backbones_;
  PredictChunks(requested_chunks, fingerprint, &owned, &devices, &summary);

  // Rescue, after a pass over the whole plan: the images no prediction registered.
  if (chunk_ids.empty() && options_.backbone.rescue && !Cancelled() && summary.cancelled.empty()) {
    const std::vector<Chunk> rescue = RescueChunks(fingerprint);
    for (const Chunk& chunk : rescue) {
      summary.rescue_chunks.push_back(chunk.chunk_id);
      summary.rescue_images += chunk.core_images.size();
    }
    PredictChunks(rescue, fingerprint, &owned, &devices, &summary);
  }

  const std::vector<chunk_t> now_present = workspace_.PredictedChunks(fingerprint);
  const std::set<chunk_t> have(now_present.begin(), now_present.end());
  for (const Chunk& chunk : plan.chunks) {
    if (!have.count(chunk.chunk_id)) summary.missing.push_back(chunk.chunk_id);
  }
  summary.seconds = SecondsSince(start);
  if (summary.missing.empty() || (chunk_ids.empty() && summary.cancelled.empty())) {
    // Every planned chunk was predicted or tried: the stage is done.
    const auto record = workspace_.ReadRecord(Stage::kInfer);
    if (!record || record->fingerprint != fingerprint || summary.inferred > 0) {
      workspace_.RecordResult(Stage::kInfer, fingerprint, summary.seconds);
    }
  }
  if (!summary.failed.empty()) {
    LogWarning("infer: chunks {} failed; the merge goes on without them (rerun to retry)",
               fmt::join(summary.failed, ","));
  }
  RecordStage(Stage::kInfer, summary.inferred == 0 && summary.failed.empty(), summary.seconds);
  return summary;
}

}  // namespace g3ar
