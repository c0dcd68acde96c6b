#include "g3ar/pipeline/pipeline.h"

#include <algorithm>
#include <chrono>
#include <functional>
#include <set>

#include <fmt/format.h>

#include <nlohmann/json.hpp>

#include "g3ar/core/binary_io.h"
#include "g3ar/core/error.h"
#include "g3ar/core/logging.h"
#include "g3ar/core/threading.h"
#include "g3ar/graph/graph_shards.h"
#include "g3ar/pipeline/thread_limit.h"
#include "merge_report.h"
#include "stage_options.h"
#include "g3ar/core/stopwatch.h"

namespace g3ar {
namespace fs = std::filesystem;
namespace {

constexpr const char* kFormatVersion = "g3ar-workspace 1";

}  // namespace

struct Pipeline::State {
  std::optional<ImageCollection> images;
  std::string images_fingerprint;
  std::shared_ptr<const Matcher> matcher;  // options.matcher's (MakeMatcher)
  std::unique_ptr<FeatureStore> store;
  std::optional<GraphBuildResult> graph;
  std::string graph_fingerprint;
  std::optional<ChunkPlan> plan;
  std::string plan_fingerprint;
  std::optional<MergeResult> merge;
  std::string merge_fingerprint;
  size_t damaged_stages = 0;  // stages whose recorded result could not be read, computed again
  GraphExecutor* graph_executor = nullptr;  // UseGraphExecutor's (not owned)
  bool graph_shard = false;  // a GraphShard call: writes only its shard's files, never the workspace
};

Pipeline::Pipeline(fs::path workspace, fs::path dataset, PipelineOptions options)
    : Pipeline(std::move(workspace), std::move(dataset), std::move(options), true) {}

Pipeline::Pipeline(fs::path workspace, fs::path dataset, PipelineOptions options, bool bind)
    : workspace_(std::move(workspace)), options_(std::move(options)), state_(std::make_unique<State>()) {
  RegisterBuiltinBackbones();
  options_.Check();
  ApplyThreadLimit(options_.num_threads);
  if (bind) {  // before workspace.json keeps them, not at the stage
    CheckBackboneSpec(options_.backbone);
    CheckMatcherAvailable(options_.matcher);
  }
  G3AR_CHECK_ARG(fs::is_directory(dataset), "dataset {} is not a folder", dataset.string());
  dataset_ = fs::absolute(dataset).lexically_normal();
  nlohmann::json settings = {{"format", kFormatVersion},
                             {"dataset", dataset_.string()},
                             {"options", nlohmann::json::parse(options_.ToJson())}};
  if (!bind) return;
  const auto lock = LockForWriting();
  WriteTextFile(workspace_.SettingsPath(), settings.dump(2) + "\n");
}

std::shared_ptr<WorkspaceLock> Pipeline::LockForWriting() const {
  G3AR_CHECK_ARG(!state_->graph_shard, "a graph shard writes only its own files, and {}'s images stage is not "
                 "recorded (or changed): run `g3ar graph {} --gather` once before the shards",
                 workspace_.root().string(), workspace_.root().string());
  return WorkspaceLock::Acquire(workspace_.root());
}

Pipeline Pipeline::Open(fs::path workspace) {
  const fs::path settings_path = workspace / "workspace.json";
  G3AR_CHECK_ARG(fs::exists(settings_path), "{} is not a g3ar workspace (no workspace.json; `g3ar run DATASET "
                                            "--workspace {}` makes one)", workspace.string(), workspace.string());
  nlohmann::json settings;
  std::string format, dataset, options;
  try {
    settings = nlohmann::json::parse(ReadTextFile(settings_path));
    format = settings.is_object() ? settings.value("format", "") : "";
    if (format == kFormatVersion) {
      dataset = settings.at("dataset").get<std::string>();
      options = settings.at("options").dump();
    }
  } catch (const nlohmann::json::exception& error) {
    G3AR_THROW_ARG("{} is not a workspace record g3ar reads ({})", settings_path.string(), error.what());
  }
  G3AR_CHECK_ARG(format == kFormatVersion, "{}: format '{}', this g3ar reads '{}'", settings_path.string(), format,
                 kFormatVersion);
  return Pipeline(std::move(workspace), dataset, PipelineOptions::FromJson(options), false);
}

Pipeline::~Pipeline() = default;
Pipeline::Pipeline(Pipeline&&) noexcept = default;
Pipeline& Pipeline::operator=(Pipeline&&) noexcept = default;

bool Pipeline::LoadOrReport(Stage stage, const fs::path& what, const std::function<void()>& load) {
  try {
    load();
    return true;
  } catch (const std::exception& error) {
    LogWarning("{} stage: {} is damaged ({}); computing the stage again", StageName(stage), what.string(),
               error.what());
    ++state_->damaged_stages;
    return false;
  }
}

void Pipeline::RecordStage(Stage stage, bool reused, double seconds) {
  StageRun run;
  run.stage = stage;
  run.reused = reused;
  run.seconds = seconds;
  run.peak_rss_bytes = PeakResidentBytes();
  const auto record = workspace_.ReadRecord(stage);
  run.recorded_seconds = record ? record->seconds : seconds;
  stage_runs_.push_back(run);
}

const ImageCollection& Pipeline::Images() {
  if (state_->images) return *state_->images;
  const auto start = std::chrono::steady_clock::now();
  ImageCollection images = ImageCollection::FromDataset(dataset_, options_.images);
  G3AR_CHECK_ARG(images.NumImages() > 0, "dataset {} holds no images", dataset_.string());
  const fs::path manifest = workspace_.StageFolder(Stage::kImages) / "manifest.csv";
  const std::string text = images.ManifestText();
  const std::string fingerprint =
      Fingerprint({kFormatVersion, dataset_.string(), StageOptionsJson(options_, Stage::kImages), text});
  // Reused only while the manifest on disk is this one (a reader of the workspace writes nothing).
  const bool reused = workspace_.HasResult(Stage::kImages, fingerprint, {manifest}) && ReadTextFile(manifest) == text;
  if (!reused) {
    const auto lock = LockForWriting();
    WriteTextFile(manifest, text);
    workspace_.RecordResult(Stage::kImages, fingerprint, SecondsSince(start));
  }
  LogInfo("images: {} in {} flights from {}", images.NumImages(), images.NumSequences(), dataset_.string());
  state_->images = std::move(images);
  state_->images_fingerprint = fingerprint;
  RecordStage(Stage::kImages, reused, SecondsSince(start));
  return *state_->images;
}

FeatureStore& Pipeline::Features() {
  if (!state_->matcher) {
    state_->matcher = MakeMatcher(options_.matcher, options_.features);
    state_->store = std::make_unique<FeatureStore>(workspace_.FeaturesFolder(), *state_->matcher);
  }
  return *state_->store;
}

std::unique_ptr<Retriever> Pipeline::MakeRetriever() {
  switch (options_.retrieval.method) {
    case RetrievalMethod::kVlad:
      return std::make_unique<VladRetriever>(Features(), options_.retrieval.vlad);
    case RetrievalMethod::kGps: {
      const ImageCollection& images = Images();
      size_t without = 0;
      for (const ImageInfo& image : images.images()) without += !image.gps.has_value();
      G3AR_CHECK_ARG(without == 0, "retrieval 'gps': {} of {} images have no GPS position (use vlad)", without,
                     images.NumImages());
      return std::make_unique<GpsRetriever>(options_.retrieval.gps);
    }
    case RetrievalMethod::kNone:
      break;
  }
  return nullptr;
}

std::string Pipeline::GraphFingerprint() {
  Images();
  Features();
  return Fingerprint({state_->images_fingerprint, StageOptionsJson(options_, Stage::kGraph), state_->matcher->Key()});
}

GraphBuilderOptions Pipeline::GraphOptions() const {
  GraphBuilderOptions graph_options = options_.graph;
  if (graph_options.num_threads == -1) graph_options.num_threads = options_.num_threads;
  return graph_options;
}

GraphTasks Pipeline::TasksForGraph() {
  const ImageCollection& images = Images();
  const GraphBuilderOptions graph_options = GraphOptions();
  GraphTasks tasks;
  tasks.images = &images;
  tasks.store = &Features();
  tasks.matcher = state_->matcher.get();
  tasks.verification = graph_options.verification;
  tasks.num_threads = graph_options.num_threads;
  tasks.feature_memory_mb = graph_options.feature_memory_mb;
  return tasks;
}

fs::path Pipeline::GraphShardsFolder() const { return workspace_.StageFolder(Stage::kGraph) / "shards"; }

std::string Pipeline::GraphShard(const struct GraphShard& shard) {
  G3AR_CHECK_ARG(options_.chunking.method == ChunkingMethod::kGraph, "chunking '{}' builds no proximity graph: "
                 "nothing to shard", ChunkingMethodName(options_.chunking.method));
  state_->graph_shard = true;
  struct Reset {
    bool* flag;
    ~Reset() { *flag = false; }
  } reset{&state_->graph_shard};
  const std::string fingerprint = GraphFingerprint();
  if (workspace_.HasResult(Stage::kGraph, fingerprint, {workspace_.StageFolder(Stage::kGraph) / "matches.g3m"})) {
    return "graph: already built (gathered); nothing left for shards";
  }
  ShardedGraphExecutor executor(GraphShardsFolder(), fingerprint, shard);
  const std::unique_ptr<Retriever> retriever = MakeRetriever();
  try {
    BuildProximityGraph(Images(), Features(), *state_->matcher, retriever.get(), GraphOptions(), &executor);
  } catch (const GraphShardDone& done) {
    return done.what();
  }
  return fmt::format("graph shard {}/{}: every step is complete, nothing left for shards: run `g3ar graph {} "
                     "--gather`", shard.index, shard.count, workspace_.root().string());
}

const GraphBuildResult& Pipeline::Graph() {
  if (state_->graph) return *state_->graph;
  const ImageCollection& images = Images();
  // One photo has no pair to verify, chunk or align: said before any work, not as a failed
  // inference after the graph stage.
  G3AR_CHECK_ARG(images.NumImages() >= 2, "dataset {} holds {} image: registration needs at least 2 photos that "
                 "overlap", dataset_.string(), images.NumImages());
  const auto start = std::chrono::steady_clock::now();
  FeatureStore& store = Features();
  const std::string fingerprint = GraphFingerprint();
  const fs::path folder = workspace_.StageFolder(Stage::kGraph);
  bool reused = workspace_.HasResult(Stage::kGraph, fingerprint, {folder / "matches.g3m"});
  if (reused) {
    reused = LoadOrReport(Stage::kGraph, folder, [&] { state_->graph = LoadGraphBuildResult(folder); });
  }
  if (!reused) {
    const auto lock = LockForWriting();
    workspace_.ForgetRecord(Stage::kGraph);
    if (options_.chunking.method != ChunkingMethod::kGraph) {
      // The baselines' chunkings use no proximity graph: an empty one (no features, no pairs).
      GraphBuildResult empty;
      empty.graph = ProximityGraph(images.NumImages());
      state_->graph = std::move(empty);
    } else {
      const std::unique_ptr<Retriever> retriever = MakeRetriever();
      state_->graph = BuildProximityGraph(images, store, *state_->matcher, retriever.get(), GraphOptions(),
                                          state_->graph_executor);
    }
    SaveGraphBuildResult(*state_->graph, folder);
    workspace_.RecordResult(Stage::kGraph, fingerprint, SecondsSince(start));
    std::error_code ignored;
    fs::remove_all(GraphShardsFolder(), ignored);  // a sharded build's files: the result holds them all now
  }
  const GraphBuildResult& graph = *state_->graph;
  LogInfo("graph: {} edges, {} components", graph.graph.NumEdges(), graph.stats.components);
  state_->graph_fingerprint = fingerprint;
  RecordStage(Stage::kGraph, reused, SecondsSince(start));
  return graph;
}

const GraphBuildResult& Pipeline::GatherGraphShards() {
  if (state_->graph) return *state_->graph;
  ShardedGraphExecutor executor(GraphShardsFolder(), GraphFingerprint(), std::nullopt);
  GraphExecutor* previous = state_->graph_executor;
  state_->graph_executor = &executor;
  struct Restore {
    GraphExecutor** slot;
    GraphExecutor* value;
    ~Restore() { *slot = value; }
  } restore{&state_->graph_executor, previous};
  return Graph();
}

void Pipeline::UseGraphExecutor(GraphExecutor* executor) { state_->graph_executor = executor; }

ChunkPlan Pipeline::ComputePlan() {
  const ChunkingStageOptions& chunking = options_.chunking;
  SequentialChunkerOptions windows;
  windows.chunk_size = chunking.chunk_budget;
  windows.overlap = chunking.overlap;
  switch (chunking.method) {
    case ChunkingMethod::kGraph:
      return Chunker(chunking).Plan(Graph().graph);
    case ChunkingMethod::kSequential:
      return SequentialChunks(Images().NumImages(), windows);
    case ChunkingMethod::kSimilarity: {
      const std::unique_ptr<Retriever> retriever = MakeRetriever();
      G3AR_CHECK_ARG(retriever != nullptr, "chunking 'similarity' needs a global descriptor: retrieval.method is "
                                           "'none' (use vlad or gps)");
      const ImageCollection& images = Images();
      if (options_.retrieval.method == RetrievalMethod::kVlad) Features().ExtractAll(images, options_.num_threads);
      return SequentialChunks(SimilarityOrder(retriever->Retrieve(images, chunking.similarity_neighbours, 0)),
                              windows);
    }
  }
  G3AR_THROW_ARG("unknown chunking method");
}

const ChunkPlan& Pipeline::Plan() {
  if (state_->plan) return *state_->plan;
  Graph();
  const auto start = std::chrono::steady_clock::now();
  const std::string fingerprint =
      Fingerprint({state_->graph_fingerprint, StageOptionsJson(options_, Stage::kChunks)});
  const fs::path path = workspace_.StageFolder(Stage::kChunks) / "plan.g3c";
  bool reused = workspace_.HasResult(Stage::kChunks, fingerprint, {path});
  if (reused) reused = LoadOrReport(Stage::kChunks, path, [&] { state_->plan = ChunkPlan::Load(path); });
  if (!reused) {
    const auto lock = LockForWriting();
    workspace_.ForgetRecord(Stage::kChunks);
    state_->plan = ComputePlan();
    state_->plan->Save(path);
    workspace_.RecordResult(Stage::kChunks, fingerprint, SecondsSince(start));
  }
  LogInfo("chunks: {} for {} images", state_->plan->chunks.size(), state_->plan->num_images);
  state_->plan_fingerprint = fingerprint;
  RecordStage(Stage::kChunks, reused, SecondsSince(start));
  return *state_->plan;
}

std::string Pipeline::InferFingerprint() {
  Plan();
  return Fingerprint({state_->plan_fingerprint, StageOptionsJson(options_, Stage::kInfer)});
}

std::vector<chunk_t> Pipeline::PredictedChunks() { return workspace_.PredictedChunks(InferFingerprint()); }

const MergeResult& Pipeline::Merge() {
  if (state_->merge) return *state_->merge;
  const ChunkPlan& plan = Plan();
  const GraphBuildResult& graph = Graph();
  const ImageCollection& images = Images();
  const auto start = std::chrono::steady_clock::now();
  const std::string infer_fingerprint = InferFingerprint();
  const std::vector<chunk_t> present = workspace_.PredictedChunks(infer_fingerprint);
  // The predictions present, with their files' sizes and times: a prediction copied in from
  // another machine, or replaced, redoes the merge.
  std::string predictions;
  for (chunk_t id : present) {
    const fs::path path = workspace_.PredictionPath(id);
    predictions += fmt::format("{}:{}:{};", id, fs::file_size(path),
                               fs::last_write_time(path).time_since_epoch().count());
  }
  const std::string fingerprint =
      Fingerprint({infer_fingerprint, StageOptionsJson(options_, Stage::kMerge), predictions});
  const fs::path report = workspace_.StageFolder(Stage::kMerge) / "merge.json";
  bool reused = workspace_.HasResult(Stage::kMerge, fingerprint, {workspace_.ReconstructionPath(), report});
  if (reused) {
    reused = LoadOrReport(Stage::kMerge, workspace_.StageFolder(Stage::kMerge), [&] {
      MergeResult merge;
      merge.reconstruction = Reconstruction::Load(workspace_.ReconstructionPath());
      ReadMergeReport(report, &merge);
      state_->merge = std::move(merge);
    });
  }
  if (!reused) {
    const auto lock = LockForWriting();
    workspace_.ForgetRecord(Stage::kMerge);
    if (present.empty()) {
      const std::optional<StageRecord> inferred = workspace_.ReadRecord(Stage::kInfer);
      G3AR_CHECK_ARG(!inferred || inferred->fingerprint != infer_fingerprint,
                     "merge: no chunk has a prediction in {}: the inference of {} failed for every chunk (its "
                     "warnings say why); rerun `g3ar infer` or `g3ar run` to try again",
                     workspace_.StageFolder(Stage::kInfer).string(), inferred ? inferred->finished_at : "");
      G3AR_THROW_ARG("merge: no chunk has a prediction in {} (run `g3ar infer` first)",
                     workspace_.StageFolder(Stage::kInfer).string());
    }
    MergeStageOptions merge_options = options_.merge;
    if (merge_options.assembler.num_threads == -1) merge_options.assembler.num_threads = options_.num_threads;
    if (merge_options.refine.num_threads == -1) merge_options.refine.num_threads = options_.num_threads;
    const std::vector<Chunk> rescue = workspace_.ReadRescuePlan(infer_fingerprint).value_or(std::vector<Chunk>());
    FeatureStore& store = Features();
    // The refinement's tracks: the edges' inlier matches and the weak pairs'.
    PairInlierMatches track_matches;
    if (merge_options.refine.mode != RefineMode::kNone) {
      track_matches = graph.inlier_matches;
      track_matches.insert(graph.weak_matches.begin(), graph.weak_matches.end());
    }
    const MergeInputs inputs{images,
                             graph.graph,
                             plan.chunks,
                             rescue,
                             present,
                             [this](chunk_t id) { return workspace_.PredictionPath(id); },
                             &track_matches,
                             [&store, &images](image_t id) { return store.Get(images, id).keypoints; },
                             {[&store, &images](image_t id) { return store.Get(images, id); }, &store.matcher()}};
    state_->merge = MergePredictions(inputs, merge_options);
    state_->merge->reconstruction.Save(workspace_.ReconstructionPath());
    WriteMergeReport(report, *state_->merge);
    workspace_.RecordResult(Stage::kMerge, fingerprint, SecondsSince(start));
    SetAsideRejectedPredictions(state_->merge->rejected_predictions);
  }
  const MergeResult& merge = *state_->merge;
  LogInfo("merge: {} of {} images registered in {} components, {} points", merge.reconstruction.NumImages(),
          images.NumImages(), merge.reconstruction.components.size(), merge.reconstruction.NumPoints());
  state_->merge_fingerprint = fingerprint;
  RecordStage(Stage::kMerge, reused, SecondsSince(start));
  return merge;
}

void Pipeline::SetAsideRejectedPredictions(const std::vector<std::pair<chunk_t, std::string>>& rejected) {
  std::set<chunk_t> done;
  for (const auto& [chunk, reason] : rejected) {
    if (!done.insert(chunk).second) continue;
    const fs::path path = workspace_.PredictionPath(chunk);
    fs::path aside = path;
    aside += ".damaged";
    std::error_code error;
    fs::rename(path, aside, error);  // kept for a look, out of every later stage's way
    workspace_.ForgetPrediction(chunk);
    LogWarning("{}: set aside as {} ({}); the next `g3ar run` or `g3ar infer` predicts chunk {} again",
               path.string(), aside.filename().string(), reason, chunk);
  }
}

void Pipeline::Forget(Stage stage) {
  const auto lock = LockForWriting();
  for (int s = static_cast<int>(stage); s < kNumStages; ++s) workspace_.ForgetRecord(static_cast<Stage>(s));
  if (stage <= Stage::kImages) state_->images.reset();
  if (stage <= Stage::kGraph) state_->graph.reset();
  if (stage <= Stage::kChunks) state_->plan.reset();
  state_->merge.reset();
}

void Pipeline::ForgetPredictions(const std::vector<chunk_t>& chunk_ids) {
  const ChunkPlan& plan = Plan();
  for (chunk_t id : chunk_ids) {  // every id before any file goes
    G3AR_CHECK_ARG(id < plan.chunks.size(), "chunk {} does not exist: the plan has chunks 0-{}", id,
                   plan.chunks.size() - 1);
  }
  const auto lock = LockForWriting();
  for (chunk_t id : chunk_ids) {
    workspace_.ForgetPrediction(id);
    fs::remove(workspace_.PredictionPath(id));
  }
  state_->merge.reset();
}

std::vector<StageRun> Pipeline::Run(std::optional<Stage> from) {
  if (from) Forget(*from);
  const size_t first = stage_runs_.size();
  Images();
  Graph();
  Plan();
  const InferenceSummary inference = Infer();
  if (!Cancelled() && inference.cancelled.empty()) Merge();
  return std::vector<StageRun>(stage_runs_.begin() + static_cast<std::ptrdiff_t>(first), stage_runs_.end());
}

namespace {

// How far the similarity puts the component's camera centres from their exact CRS positions (the
// fit's max_m also covers far sparse and dense points, where the Earth's curvature grows).
double CameraResidualMax(const Reconstruction& reconstruction, uint32_t component, const CrsTransform& transform,
                         const CrsSimilarity& fit) {
  double max = 0;
  for (const RegisteredImage& image : reconstruction.images) {
    if (image.component != component) continue;
    const Eigen::Vector3d centre = image.ProjectionCenter();
    max = std::max(max, (fit.crs_from_world * centre - transform.FromEnu(centre)).norm());
  }
  return max;
}

nlohmann::ordered_json MatrixJson(const Sim3d& transform) {  // 4 x 4, row-major
  const Eigen::Matrix4d m = transform.ToMatrix();
  nlohmann::ordered_json matrix = nlohmann::ordered_json::array();
  for (int r = 0; r < 4; ++r) matrix.push_back({m(r, 0), m(r, 1), m(r, 2), m(r, 3)});
  return matrix;
}

nlohmann::ordered_json CrsJson(const CrsTransform& transform, const CrsSimilarity& fit, double cameras_max_m) {
  nlohmann::ordered_json json;
  json["crs"] = transform.definition();
  json["name"] = transform.name();
  json["horizontal_epsg"] = transform.horizontal_epsg();
  json["vertical_datum"] = transform.vertical_datum();
  json["ballpark_heights"] = transform.ballpark_heights();
  json["crs_from_world"] = MatrixJson(fit.crs_from_world);
  json["scale"] = fit.crs_from_world.scale;
  json["fit"] = {
      {"samples", fit.num_samples}, {"rms_m", fit.rms_m}, {"max_m", fit.max_m}, {"cameras_max_m", cameras_max_m}};
  json["wkt"] = transform.wkt2();
  return json;
}

// exports/georeference.json: where a georeferenced component's frame lies on the Earth.
void WriteGeoreferenceJson(const fs::path& path, const GeoreferenceResult& georeference,
                           const Reconstruction& reconstruction, const CrsTransform* utm, const CrsSimilarity& utm_fit,
                           const std::string& utm_error, const CrsTransform* other, const CrsSimilarity* other_fit) {
  const auto cameras_max = [&](const CrsTransform& transform, const CrsSimilarity& fit) {
    return CameraResidualMax(reconstruction, georeference.component, transform, fit);
  };
  nlohmann::ordered_json json;
  json["component"] = georeference.component;
  json["world_frame"] = "local east-north-up (x east, y north, z up) in metres, tangent at the origin";
  json["origin"] = {{"latitude", georeference.origin.x()},
                    {"longitude", georeference.origin.y()},
                    {"height_m", georeference.origin.z()}};
  json["vertical_datum"] = "EGM96 height (EPSG:5773): EXIF GPSAltitude is above mean sea level, and the world "
                           "frame's heights are too";
  json["gps_fit"] = {{"images", georeference.num_images},
                     {"mean_error_m", georeference.mean_error_m},
                     {"median_error_m", georeference.median_error_m},
                     {"max_error_m", georeference.max_error_m}};
  if (utm != nullptr) {
    nlohmann::ordered_json utm_json = CrsJson(*utm, utm_fit, cameras_max(*utm, utm_fit));
    utm_json["epsg"] = utm->horizontal_epsg();
    utm_json["zone"] = fmt::format("{}{}", utm->horizontal_epsg() % 100, utm->horizontal_epsg() < 32700 ? "N" : "S");
    utm_json.erase("crs_from_world");  // the top level's utm_from_world
    json["utm"] = utm_json;
    json["utm_from_world"] = MatrixJson(utm_fit.crs_from_world);
  } else {
    json["utm"] = {{"error", utm_error}};  // e.g. a survey beyond UTM's latitudes
  }
  if (other != nullptr && other_fit != nullptr) {
    json["export_crs"] = CrsJson(*other, *other_fit, cameras_max(*other, *other_fit));
  }
  WriteTextFile(path, json.dump(2) + "\n");
}

}  // namespace

fs::path Pipeline::Export(ExportFormat format, const fs::path& out, std::optional<uint32_t> component,
                          const PointExportOptions& points, const std::string& crs) {
  const auto lock = LockForWriting();
  const MergeResult& merge = Merge();
  const uint32_t exported = component.value_or(merge.LargestComponent());
  G3AR_CHECK_ARG(exported < merge.reconstruction.components.size(), "component {} does not exist (the model has {})",
                 exported, merge.reconstruction.components.size());
  const std::string wanted = !crs.empty() ? crs : format == ExportFormat::kLas ? "utm" : "enu";
  const CrsKind kind = CrsKindOf(wanted);
  const bool local = kind == CrsKind::kLocal;
  const bool want_utm = kind == CrsKind::kUtm;
  const GeoreferenceResult* georeference = nullptr;
  for (const GeoreferenceResult& g : merge.georeference) {
    if (g.component == exported) georeference = &g;
  }
  G3AR_CHECK_ARG(local || georeference != nullptr,
                 "component {} is not georeferenced (it needs {} or more registered images with GPS that do not lie "
                 "on one line): export it with --crs enu", exported, options_.merge.georeference_options.min_images);
  std::unique_ptr<CrsTransform> utm, other;
  CrsSimilarity utm_fit, other_fit;
  if (georeference != nullptr) {
    const std::vector<Eigen::Vector3d> samples = ComponentSamples(merge.reconstruction, exported);
    // The UTM part of georeference.json is written with every export; only an export in UTM
    // needs it to exist (a polar survey has no UTM zone and exports in ENU or its own CRS).
    std::string utm_error;
    try {
      utm = std::make_unique<CrsTransform>(georeference->origin, "utm");
      utm_fit = FitCrsSimilarity(*utm, samples);
    } catch (const std::exception& error) {
      if (want_utm) throw;
      utm.reset();
      utm_error = error.what();
      LogWarning("export: no UTM frame for component {} ({}); georeference.json has no utm_from_world", exported,
                 utm_error);
    }
    if (!local && !want_utm) {
      other = std::make_unique<CrsTransform>(georeference->origin, wanted);
      other_fit = FitCrsSimilarity(*other, samples);
    }
    if (lock != nullptr) {
      WriteGeoreferenceJson(workspace_.ExportsFolder() / "georeference.json", *georeference, merge.reconstruction,
                            utm.get(), utm_fit, utm_error, other.get(), other ? &other_fit : nullptr);
    } else {
      LogWarning("workspace {} is read-only: exports/georeference.json not written", workspace_.root().string());
    }
  }
  ExportCrs export_crs;
  if (!local) {
    export_crs.transform = other ? other.get() : utm.get();
    export_crs.similarity = other ? other_fit : utm_fit;
    LogInfo("export: {} in {} (the poses' similarity is within {:.3f} m of the exact map at the cameras, {:.3f} m "
            "rms and {:.3f} m max over the component's points)",
            ExportFormatName(format), export_crs.transform->name(),
            CameraResidualMax(merge.reconstruction, exported, *export_crs.transform, export_crs.similarity),
            export_crs.similarity.rms_m, export_crs.similarity.max_m);
  }
  return ExportReconstruction(format, out, merge.reconstruction, Images(), exported, points,
                              local ? nullptr : &export_crs);
}

EvaluationResult Pipeline::Evaluate(const fs::path& gt_folder, const fs::path& metrics_path) {
  const auto lock = LockForWriting();  // null: this process cannot write the workspace
  const EvaluationResult result = EvaluateAgainstGroundTruth(Merge().reconstruction, Images(), gt_folder);
  nlohmann::json json = nlohmann::json::parse(PoseEvaluationToJson(result.poses, result.chamfer));
  json["ground_truth"] = fs::absolute(gt_folder).lexically_normal().string();
  json["extent"] = result.extent;
  json["ate_relative"] = result.ate_relative;
  json["reference_unmatched"] = result.reference_unmatched;
  if (!metrics_path.empty()) {
    if (metrics_path.has_parent_path()) fs::create_directories(metrics_path.parent_path());
    WriteTextFile(metrics_path, json.dump(2) + "\n");
  } else if (lock == nullptr) {
    LogWarning("workspace {} is read-only: the metrics are not written (give a path for them: `g3ar eval ... --out "
               "FILE`)", workspace_.root().string());
  } else {
    fs::create_directories(workspace_.EvalFolder());
    WriteTextFile(workspace_.EvalFolder() / "metrics.json", json.dump(2) + "\n");
  }
  return result;
}

std::string Pipeline::WriteSummary() const {
  const auto lock = LockForWriting();
  nlohmann::json stages = nlohmann::json::array();
  size_t peak = 0;
  for (const StageRun& run : stage_runs_) {
    stages.push_back({{"stage", StageName(run.stage)},
                      {"reused", run.reused},
                      {"seconds", run.seconds},
                      {"recorded_seconds", run.recorded_seconds},
                      {"peak_rss_bytes", run.peak_rss_bytes}});
    peak = std::max(peak, run.peak_rss_bytes);
  }
  nlohmann::json json = {{"dataset", dataset_.string()}, {"workspace", fs::absolute(workspace_.root()).string()},
                         {"backbone", options_.backbone.spec}, {"preset", options_.preset},
                         {"stages", stages}, {"peak_rss_bytes", peak}};
  if (state_->images) json["images"] = state_->images->NumImages();
  if (state_->graph) {
    json["graph_edges"] = state_->graph->graph.NumEdges();
    json["graph_components"] = state_->graph->stats.components;
  }
  if (state_->plan) json["chunks"] = state_->plan->chunks.size();
  json["damaged_stages_recomputed"] = state_->damaged_stages;
  if (state_->merge) {
    const MergeResult& merge = *state_->merge;
    json["registered"] = merge.reconstruction.NumImages();
    json["components"] = merge.reconstruction.components.size();
    json["points"] = merge.reconstruction.NumPoints();
    json["missing_chunks"] = merge.missing_chunks;
    // Set aside (chunk_NNNNN.g3p.damaged) and predicted again by the next inference.
    nlohmann::json rejected = nlohmann::json::array();
    for (const auto& [chunk, reason] : merge.rejected_predictions) rejected.push_back(chunk);
    json["rejected_predictions"] = rejected;
    size_t failed = 0;
    for (const EdgeAlignment& alignment : merge.alignments) failed += !alignment.ok();
    json["failed_alignments"] = failed;
  }
  const std::string text = json.dump(2);
  WriteTextFile(workspace_.SummaryPath(), text + "\n");
  return text;
}

}  // namespace g3ar
