#include "g3ar/pipeline/pipeline.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <fstream>
#include <mutex>
#include <set>
#include <sstream>
#include <thread>
#include <unordered_map>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "g3ar/backbone/classical_backbone.h"
#include "g3ar/core/binary_io.h"
#include "g3ar/core/enum_names.h"
#include "g3ar/core/error.h"
#include "g3ar/core/geodesy.h"
#include "g3ar/core/logging.h"
#include "g3ar/core/progress.h"
#include "g3ar/core/threading.h"
#include "g3ar/io/colmap_text.h"
#include "g3ar/io/exports.h"
#include "g3ar/io/ply.h"
#include "g3ar/merge/chunk_graph.h"
#include "g3ar/synth/simulated_backbone.h"
#include "g3ar/synth/survey.h"
#include "merge_report.h"
#include "stage_options.h"

namespace g3ar {
namespace fs = std::filesystem;
namespace {

constexpr const char* kFormatVersion = "g3ar-workspace 1";

double Since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

std::string ReadText(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  G3AR_CHECK_ARG(in.good(), "cannot read {}", path.string());
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

// The registry of backbone kinds.
std::mutex& RegistryMutex() {
  static std::mutex mutex;
  return mutex;
}
std::map<std::string, BackboneFactory>& Registry();

std::unique_ptr<Backbone> MakeClassical(const std::string& argument, const BackboneContext& context) {
  G3AR_CHECK_ARG(argument.empty(), "backbone 'classical' takes no argument, got 'classical:{}'", argument);
  return std::make_unique<ClassicalBackbone>(context.features, context.matcher, context.graph,
                                             context.options.backbone.classical);
}

// The survey behind a synthetic dataset, from the preset and seed `g3ar synth` recorded in
// gt/survey.json; one per (preset, seed) while a backbone uses it.
std::shared_ptr<const SyntheticSurvey> SurveyOfDataset(const fs::path& dataset, const ImageCollection& images) {
  const fs::path path = dataset / "gt" / "survey.json";
  G3AR_CHECK_ARG(fs::exists(path), "backbone 'simulated' needs a synthetic dataset: {} is missing (make one with "
                                   "`g3ar synth`)", path.string());
  const nlohmann::json json = nlohmann::json::parse(ReadText(path));
  const std::string preset = json.at("preset").get<std::string>();
  const uint64_t seed = json.at("seed").get<uint64_t>();
  static std::mutex mutex;
  static std::map<std::pair<std::string, uint64_t>, std::weak_ptr<const SyntheticSurvey>> cache;
  std::lock_guard<std::mutex> lock(mutex);
  std::shared_ptr<const SyntheticSurvey> survey = cache[{preset, seed}].lock();
  if (!survey) {
    survey = std::make_shared<const SyntheticSurvey>(SyntheticSurvey::Make(SurveyOptions::Preset(preset, seed)));
    cache[{preset, seed}] = survey;
  }
  for (const ImageInfo& image : images.images()) {
    G3AR_CHECK_ARG(survey->FindImage(image.name).has_value(),
                   "backbone 'simulated': image {} is not part of the '{}' survey (seed {}) that {} names", image.name,
                   preset, seed, path.string());
  }
  return survey;
}

std::unique_ptr<Backbone> MakeSimulated(const std::string& argument, const BackboneContext& context) {
  SimulatedBackboneOptions options = SimulatedBackboneOptions::Preset(argument.empty() ? "pi3" : argument);
  options.seed = context.options.backbone.simulated_seed;
  return std::make_unique<SimulatedBackbone>(SurveyOfDataset(context.dataset, context.images), options);
}

std::map<std::string, BackboneFactory>& Registry() {
  static std::map<std::string, BackboneFactory> registry = {{"classical", &MakeClassical},
                                                            {"simulated", &MakeSimulated}};
  return registry;
}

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

// Points the cloud would get from one image at stride 1.
size_t PointBudgetOf(const ImagePrediction& image, const ChunkPrediction& chunk) {
  return (image.IsDense() ? static_cast<size_t>(chunk.height) * chunk.width : image.keypoints.size()) +
         image.unread_samples;
}

}  // namespace

void RegisterBackbone(const std::string& kind, BackboneFactory factory) {
  G3AR_CHECK_ARG(!kind.empty() && kind.find(':') == std::string::npos, "backbone kind '{}' must be a word", kind);
  G3AR_CHECK_ARG(static_cast<bool>(factory), "backbone kind '{}': empty factory", kind);
  std::lock_guard<std::mutex> lock(RegistryMutex());
  Registry()[kind] = std::move(factory);
}

std::vector<std::string> RegisteredBackbones() {
  std::lock_guard<std::mutex> lock(RegistryMutex());
  std::vector<std::string> kinds;
  for (const auto& entry : Registry()) kinds.push_back(entry.first);
  return kinds;
}

uint32_t MergeResult::LargestComponent() const {
  uint32_t best = 0;
  for (uint32_t c = 0; c < reconstruction.components.size(); ++c) {
    if (reconstruction.components[c].num_images > reconstruction.components[best].num_images) best = c;
  }
  return best;
}

const char* ExportFormatName(ExportFormat format) {
  switch (format) {
    case ExportFormat::kColmapText:
      return "colmap-text";
    case ExportFormat::kColmapBinary:
      return "colmap-binary";
    case ExportFormat::kPly:
      return "ply";
    case ExportFormat::kNerfstudio:
      return "nerfstudio";
  }
  return "unknown";
}

ExportFormat ExportFormatFromName(const std::string& name) {
  return EnumFromName(name,
                      std::array{ExportFormat::kColmapText, ExportFormat::kColmapBinary, ExportFormat::kPly,
                                 ExportFormat::kNerfstudio},
                      &ExportFormatName, "export format");
}

EvaluationResult EvaluateAgainstGroundTruth(const Reconstruction& reconstruction, const ImageCollection& images,
                                            const fs::path& gt_folder) {
  const ColmapModel model = ReadColmapTextModel(gt_folder);
  std::unordered_map<camera_t, const Camera*> cameras;
  for (const Camera& camera : model.cameras) cameras[camera.camera_id] = &camera;
  EvaluationResult result;
  std::vector<RegisteredImage> reference;
  for (const ColmapImage& image : model.images) {
    const std::optional<image_t> id = images.FindImage(image.name);
    if (!id) {
      ++result.reference_unmatched;
      continue;
    }
    RegisteredImage entry;
    entry.image_id = *id;
    entry.cam_from_world = image.cam_from_world;
    const auto camera = cameras.find(image.camera_id);
    if (camera != cameras.end()) entry.camera = *camera->second;
    reference.push_back(entry);
  }
  G3AR_CHECK_ARG(!reference.empty(), "{}: none of its {} images is in the collection ({} images)", gt_folder.string(),
                 model.images.size(), images.NumImages());
  result.poses = EvaluatePoses(reconstruction, reference);
  Eigen::Vector3d low = Eigen::Vector3d::Constant(INFINITY), high = -low;
  for (const RegisteredImage& image : reference) {
    low = low.cwiseMin(image.ProjectionCenter());
    high = high.cwiseMax(image.ProjectionCenter());
  }
  result.extent = (high - low).norm();
  result.ate_relative = result.extent > 0 ? result.poses.ate_rmse / result.extent : 0.0;

  const fs::path ply = gt_folder / "points.ply";
  if (fs::exists(ply) && reconstruction.NumPoints() > 0) {
    // Each component's points go to the reference frame with that component's pose alignment;
    // both clouds are thinned to at most kMaxPoints (uniform stride) to bound the cost.
    constexpr size_t kMaxPoints = 300000;
    std::map<uint32_t, Sim3d> alignment(result.poses.component_alignments.begin(),
                                        result.poses.component_alignments.end());
    std::vector<Eigen::Vector3d> estimated;
    for (size_t k = 0; k < reconstruction.NumPoints(); ++k) {
      const auto it = alignment.find(reconstruction.point_component[k]);
      if (it == alignment.end()) continue;
      estimated.push_back(it->second * reconstruction.points.row(k).transpose().cast<double>());
    }
    const PointCloud truth = ReadPly(ply);
    const auto thin = [&](size_t count, const auto& get) {
      const size_t stride = std::max<size_t>(1, (count + kMaxPoints - 1) / kMaxPoints);
      Points3d points((count + stride - 1) / stride, 3);
      for (size_t k = 0, row = 0; k < count; k += stride, ++row) points.row(row) = get(k).transpose();
      return points;
    };
    if (!estimated.empty() && !truth.points.empty()) {
      const Points3d estimate_points = thin(estimated.size(), [&](size_t k) { return estimated[k]; });
      const Points3d truth_points =
          thin(truth.points.size(), [&](size_t k) { return Eigen::Vector3d(truth.points[k].cast<double>()); });
      result.chamfer = ComputeChamferL1(estimate_points, truth_points);
    }
  }
  return result;
}

struct Pipeline::State {
  std::optional<ImageCollection> images;
  std::string images_fingerprint;
  std::unique_ptr<SiftMatcher> matcher;
  std::unique_ptr<FeatureStore> store;
  std::optional<GraphBuildResult> graph;
  std::string graph_fingerprint;
  std::optional<ChunkPlan> plan;
  std::string plan_fingerprint;
  std::optional<MergeResult> merge;
  std::string merge_fingerprint;
};

Pipeline::Pipeline(fs::path workspace, fs::path dataset, PipelineOptions options)
    : workspace_(std::move(workspace)), options_(std::move(options)), state_(std::make_unique<State>()) {
  options_.Check();
  G3AR_CHECK_ARG(fs::is_directory(dataset), "dataset {} is not a folder", dataset.string());
  dataset_ = fs::absolute(dataset).lexically_normal();
  nlohmann::json settings = {{"format", kFormatVersion},
                             {"dataset", dataset_.string()},
                             {"options", nlohmann::json::parse(options_.ToJson())}};
  WriteTextFile(workspace_.SettingsPath(), settings.dump(2) + "\n");
}

Pipeline Pipeline::Open(fs::path workspace) {
  const fs::path settings_path = workspace / "workspace.json";
  G3AR_CHECK_ARG(fs::exists(settings_path), "{} is not a g3ar workspace (no workspace.json; `g3ar run DATASET "
                                            "--workspace {}` makes one)", workspace.string(), workspace.string());
  nlohmann::json settings;
  try {
    settings = nlohmann::json::parse(ReadText(settings_path));
  } catch (const nlohmann::json::exception& error) {
    G3AR_CHECK_ARG(false, "{} is not valid JSON ({})", settings_path.string(), error.what());
  }
  G3AR_CHECK_ARG(settings.value("format", "") == kFormatVersion, "{}: format '{}', this g3ar reads '{}'",
                 settings_path.string(), settings.value("format", ""), kFormatVersion);
  return Pipeline(std::move(workspace), settings.at("dataset").get<std::string>(),
                  PipelineOptions::FromJson(settings.at("options").dump()));
}

Pipeline::~Pipeline() = default;
Pipeline::Pipeline(Pipeline&&) noexcept = default;
Pipeline& Pipeline::operator=(Pipeline&&) noexcept = default;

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
  const fs::path folder = workspace_.StageFolder(Stage::kImages);
  fs::create_directories(folder);
  const fs::path manifest = folder / "manifest.csv";
  const fs::path fresh = folder / "manifest.csv.partial";
  images.WriteManifest(fresh);
  const std::string content = ReadText(fresh);
  const std::string fingerprint =
      Fingerprint({kFormatVersion, dataset_.string(), StageOptionsJson(options_, Stage::kImages), content});
  const auto record = workspace_.ReadRecord(Stage::kImages);
  const bool reused = record && record->fingerprint == fingerprint && fs::exists(manifest);
  fs::rename(fresh, manifest);
  if (!reused) {
    workspace_.WriteRecord(Stage::kImages, {fingerprint, Since(start), PeakResidentBytes(), NowUtc()});
  }
  LogInfo("images: {} in {} flights from {}", images.NumImages(), images.NumSequences(), dataset_.string());
  state_->images = std::move(images);
  state_->images_fingerprint = fingerprint;
  RecordStage(Stage::kImages, reused, Since(start));
  return *state_->images;
}

std::unique_ptr<Retriever> Pipeline::MakeRetriever() {
  if (!state_->matcher) {
    state_->matcher = std::make_unique<SiftMatcher>(options_.features);
    state_->store = std::make_unique<FeatureStore>(workspace_.FeaturesFolder(), *state_->matcher);
  }
  switch (options_.retrieval.method) {
    case RetrievalMethod::kVlad:
      return std::make_unique<VladRetriever>(*state_->store, options_.retrieval.vlad);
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

const GraphBuildResult& Pipeline::Graph() {
  if (state_->graph) return *state_->graph;
  const ImageCollection& images = Images();
  const auto start = std::chrono::steady_clock::now();
  if (!state_->matcher) {
    state_->matcher = std::make_unique<SiftMatcher>(options_.features);
    state_->store = std::make_unique<FeatureStore>(workspace_.FeaturesFolder(), *state_->matcher);
  }
  const std::string fingerprint = Fingerprint({state_->images_fingerprint, StageOptionsJson(options_, Stage::kGraph),
                                               state_->matcher->Key()});
  const fs::path folder = workspace_.StageFolder(Stage::kGraph);
  const auto record = workspace_.ReadRecord(Stage::kGraph);
  const bool reused = record && record->fingerprint == fingerprint && fs::exists(folder / "matches.g3m");
  if (reused) {
    state_->graph = LoadGraphBuildResult(folder);
  } else if (options_.chunking.method != ChunkingMethod::kGraph) {
    // The baselines' chunkings use no proximity graph: an empty one (no features, no pairs).
    workspace_.ForgetRecord(Stage::kGraph);
    GraphBuildResult empty;
    empty.graph = ProximityGraph(images.NumImages());
    state_->graph = std::move(empty);
    SaveGraphBuildResult(*state_->graph, folder);
    workspace_.WriteRecord(Stage::kGraph, {fingerprint, Since(start), PeakResidentBytes(), NowUtc()});
  } else {
    workspace_.ForgetRecord(Stage::kGraph);
    GraphBuilderOptions graph_options = options_.graph;
    if (graph_options.num_threads == -1) graph_options.num_threads = options_.num_threads;
    const std::unique_ptr<Retriever> retriever = MakeRetriever();
    state_->store->ExtractAll(images, options_.num_threads);
    state_->graph = BuildProximityGraph(images, *state_->store, *state_->matcher, retriever.get(), graph_options);
    SaveGraphBuildResult(*state_->graph, folder);
    workspace_.WriteRecord(Stage::kGraph, {fingerprint, Since(start), PeakResidentBytes(), NowUtc()});
  }
  const GraphBuildResult& graph = *state_->graph;
  LogInfo("graph: {} edges, {} components", graph.graph.NumEdges(), graph.stats.components);
  state_->graph_fingerprint = fingerprint;
  RecordStage(Stage::kGraph, reused, Since(start));
  return graph;
}

const ChunkPlan& Pipeline::Plan() {
  if (state_->plan) return *state_->plan;
  const GraphBuildResult& graph = Graph();
  const auto start = std::chrono::steady_clock::now();
  const std::string fingerprint =
      Fingerprint({state_->graph_fingerprint, StageOptionsJson(options_, Stage::kChunks)});
  const fs::path path = workspace_.StageFolder(Stage::kChunks) / "plan.g3c";
  const auto record = workspace_.ReadRecord(Stage::kChunks);
  const bool reused = record && record->fingerprint == fingerprint && fs::exists(path);
  if (reused) {
    state_->plan = ChunkPlan::Load(path);
  } else {
    workspace_.ForgetRecord(Stage::kChunks);
    const ChunkingStageOptions& chunking = options_.chunking;
    SequentialChunkerOptions windows;
    windows.chunk_size = chunking.chunk_budget;
    windows.overlap = chunking.overlap;
    switch (chunking.method) {
      case ChunkingMethod::kGraph:
        state_->plan = Chunker(chunking).Plan(graph.graph);
        break;
      case ChunkingMethod::kSequential:
        state_->plan = SequentialChunks(Images().NumImages(), windows);
        break;
      case ChunkingMethod::kSimilarity: {
        const std::unique_ptr<Retriever> retriever = MakeRetriever();
        G3AR_CHECK_ARG(retriever != nullptr, "chunking 'similarity' needs a global descriptor: retrieval.method is "
                                             "'none' (use vlad or gps)");
        const ImageCollection& images = Images();
        if (options_.retrieval.method == RetrievalMethod::kVlad) state_->store->ExtractAll(images, options_.num_threads);
        const std::vector<image_t> order =
            SimilarityOrder(retriever->Retrieve(images, chunking.similarity_neighbours, 0));
        state_->plan = SequentialChunks(order, windows);
        break;
      }
    }
    state_->plan->Save(path);
    workspace_.WriteRecord(Stage::kChunks, {fingerprint, Since(start), PeakResidentBytes(), NowUtc()});
  }
  LogInfo("chunks: {} for {} images", state_->plan->chunks.size(), state_->plan->num_images);
  state_->plan_fingerprint = fingerprint;
  RecordStage(Stage::kChunks, reused, Since(start));
  return *state_->plan;
}

std::string Pipeline::InferFingerprint() {
  Plan();
  return Fingerprint({state_->plan_fingerprint, StageOptionsJson(options_, Stage::kInfer)});
}

std::vector<chunk_t> Pipeline::PredictedChunks() { return workspace_.PredictedChunks(InferFingerprint()); }

void Pipeline::UseBackbones(std::vector<Backbone*> backbones) {
  for (const Backbone* backbone : backbones) G3AR_CHECK_ARG(backbone != nullptr, "UseBackbones: null backbone");
  external_backbones_ = std::move(backbones);
}

std::vector<std::unique_ptr<Backbone>> Pipeline::MakeBackbones(size_t count) {
  const std::string kind = options_.backbone.Kind();
  BackboneFactory factory;
  {
    std::lock_guard<std::mutex> lock(RegistryMutex());
    const auto it = Registry().find(kind);
    if (it != Registry().end()) factory = it->second;
  }
  if (!factory) {
    std::string known;
    for (const std::string& name : RegisteredBackbones()) known += (known.empty() ? "" : " | ") + name;
    G3AR_CHECK_ARG(kind != "torchscript", "backbone '{}': this g3ar was built without libtorch (G3AR_WITH_TORCH)",
                   options_.backbone.spec);
    G3AR_CHECK_ARG(kind != "python", "backbone '{}': Python backbones run from `python -m g3ar` or g3ar.Pipeline",
                   options_.backbone.spec);
    G3AR_CHECK_ARG(false, "unknown backbone '{}' (known: {})", options_.backbone.spec, known);
  }
  std::vector<std::unique_ptr<Backbone>> backbones;
  for (size_t worker = 0; worker < count; ++worker) {
    const BackboneContext context{options_, dataset_, *state_->images, *state_->store, *state_->matcher,
                                  *state_->graph, worker};
    backbones.push_back(factory(options_.backbone.Argument(), context));
  }
  return backbones;
}

std::vector<Chunk> PlanRescueChunks(const ImageCollection& images, const GraphBuildResult& graph,
                                    const std::vector<uint8_t>& registered, int anchors_per_image,
                                    int chunk_budget, chunk_t first_id, int context) {
  const size_t n = images.NumImages();
  G3AR_CHECK_ARG(registered.size() == n && graph.graph.NumImages() == n,
                 "rescue: {} registration flags and a graph of {} images for {} images", registered.size(),
                 graph.graph.NumImages(), n);
  G3AR_CHECK_ARG(anchors_per_image >= 1 && chunk_budget >= 2 && context >= 0,
                 "rescue: anchors_per_image {}, chunk_budget {} and context {}", anchors_per_image, chunk_budget,
                 context);
  // Anchors of each unregistered image, strongest first: graph edges, sub-threshold pairs, GPS.
  std::vector<std::vector<image_t>> anchors(n);
  std::vector<std::vector<std::pair<double, image_t>>> weak(n);
  for (const PairAttempt& attempt : graph.attempts) {
    if (attempt.num_inliers == 0 || graph.graph.FindEdge(attempt.image_id1, attempt.image_id2).has_value()) continue;
    weak[attempt.image_id1].emplace_back(attempt.num_inliers, attempt.image_id2);
    weak[attempt.image_id2].emplace_back(attempt.num_inliers, attempt.image_id1);
  }
  std::optional<EnuFrame> enu;
  if (std::any_of(images.images().begin(), images.images().end(), [](const ImageInfo& i) { return i.gps.has_value(); })) {
    enu.emplace(EnuOriginOf(images));
  }
  const auto position = [&](image_t id) {
    const GpsPosition& gps = *images.Image(id).gps;
    return enu->EnuFromGeodetic({gps.latitude, gps.longitude, gps.altitude});
  };
  std::vector<image_t> lost;
  for (image_t id = 0; id < n; ++id) {
    if (registered[id]) continue;
    std::vector<std::pair<double, image_t>> ranked;
    for (uint32_t e : graph.graph.IncidentEdges(id)) {
      const ProximityEdge& edge = graph.graph.edges()[e];
      const image_t other = edge.image_id1 == id ? edge.image_id2 : edge.image_id1;
      if (registered[other]) ranked.emplace_back(edge.weight, other);
    }
    std::sort(ranked.rbegin(), ranked.rend());
    std::vector<std::pair<double, image_t>> sub = weak[id];
    std::sort(sub.rbegin(), sub.rend());
    for (const auto& [score, other] : sub) {
      if (registered[other]) ranked.emplace_back(score, other);
    }
    if (enu && images.Image(id).gps) {
      std::vector<std::pair<double, image_t>> near;
      for (image_t other = 0; other < n; ++other) {
        if (registered[other] && images.Image(other).gps) near.emplace_back((position(other) - position(id)).norm(), other);
      }
      std::sort(near.begin(), near.end());
      for (const auto& [distance, other] : near) ranked.emplace_back(-distance, other);
    }
    for (const auto& [score, other] : ranked) {
      if (static_cast<int>(anchors[id].size()) >= anchors_per_image) break;
      if (std::find(anchors[id].begin(), anchors[id].end(), other) == anchors[id].end()) anchors[id].push_back(other);
    }
    if (!anchors[id].empty()) lost.push_back(id);
  }
  // Groups: unregistered images that graph edges connect stay together.
  std::vector<int> group(n, -1);
  std::vector<std::vector<image_t>> groups;
  for (image_t seed : lost) {
    if (group[seed] >= 0) continue;
    group[seed] = static_cast<int>(groups.size());
    groups.push_back({seed});
    for (size_t head = 0; head < groups.back().size(); ++head) {
      const image_t id = groups.back()[head];
      for (uint32_t e : graph.graph.IncidentEdges(id)) {
        const ProximityEdge& edge = graph.graph.edges()[e];
        const image_t other = edge.image_id1 == id ? edge.image_id2 : edge.image_id1;
        if (!registered[other] && !anchors[other].empty() && group[other] < 0) {
          group[other] = group[seed];
          groups.back().push_back(other);
        }
      }
    }
  }
  std::vector<Chunk> chunks;
  const size_t piece = static_cast<size_t>(std::max(1, chunk_budget / (1 + anchors_per_image)));
  for (std::vector<image_t>& members : groups) {
    std::sort(members.begin(), members.end());
    for (size_t begin = 0; begin < members.size(); begin += piece) {
      Chunk chunk;
      chunk.chunk_id = first_id + static_cast<chunk_t>(chunks.size());
      chunk.core_images.assign(members.begin() + begin, members.begin() + std::min(members.size(), begin + piece));
      chunk.members = chunk.core_images;
      for (size_t rank = 0; rank < static_cast<size_t>(anchors_per_image); ++rank) {
        for (image_t id : chunk.core_images) {
          if (rank < anchors[id].size() && static_cast<int>(chunk.members.size()) < chunk_budget &&
              std::find(chunk.members.begin(), chunk.members.end(), anchors[id][rank]) == chunk.members.end()) {
            chunk.members.push_back(anchors[id][rank]);
          }
        }
      }
      // Context: the anchors' registered graph neighbours, strongest edges first.
      const size_t limit = std::min(static_cast<size_t>(chunk_budget), chunk.members.size() + context);
      std::vector<std::pair<double, image_t>> around;
      for (size_t k = chunk.core_images.size(); k < chunk.members.size(); ++k) {
        for (uint32_t e : graph.graph.IncidentEdges(chunk.members[k])) {
          const ProximityEdge& edge = graph.graph.edges()[e];
          const image_t other = edge.image_id1 == chunk.members[k] ? edge.image_id2 : edge.image_id1;
          if (registered[other]) around.emplace_back(edge.weight, other);
        }
      }
      std::stable_sort(around.begin(), around.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
      for (const auto& [weight, other] : around) {
        if (chunk.members.size() >= limit) break;
        if (std::find(chunk.members.begin(), chunk.members.end(), other) == chunk.members.end()) {
          chunk.members.push_back(other);
        }
      }
      chunks.push_back(std::move(chunk));
    }
  }
  return chunks;
}

namespace {

void WriteRescuePlan(const fs::path& path, const std::string& fingerprint, const std::vector<Chunk>& chunks) {
  nlohmann::json list = nlohmann::json::array();
  for (const Chunk& chunk : chunks) {
    list.push_back({{"chunk", chunk.chunk_id}, {"core_images", chunk.core_images}, {"members", chunk.members}});
  }
  fs::create_directories(path.parent_path());
  WriteTextFile(path, nlohmann::json({{"fingerprint", fingerprint}, {"chunks", list}}).dump(2) + "\n");
}

}  // namespace

std::optional<std::vector<Chunk>> Pipeline::RescueChunks(const std::string& fingerprint) const {
  const fs::path path = workspace_.RescuePlanPath();
  if (!fs::exists(path)) return std::nullopt;
  try {
    const nlohmann::json json = nlohmann::json::parse(ReadText(path));
    if (json.at("fingerprint").get<std::string>() != fingerprint) return std::nullopt;
    std::vector<Chunk> chunks;
    for (const nlohmann::json& entry : json.at("chunks")) {
      Chunk chunk;
      chunk.chunk_id = entry.at("chunk").get<chunk_t>();
      chunk.core_images = entry.at("core_images").get<std::vector<image_t>>();
      chunk.members = entry.at("members").get<std::vector<image_t>>();
      chunk.Check();
      chunks.push_back(std::move(chunk));
    }
    return chunks;
  } catch (const std::exception& error) {
    LogWarning("{} is not a rescue plan g3ar reads ({}); planning it again", path.string(), error.what());
    return std::nullopt;
  }
}

InferenceSummary Pipeline::Infer(const std::vector<chunk_t>& chunk_ids) {
  const ChunkPlan& plan = Plan();
  const ImageCollection& images = Images();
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
  for (chunk_t id : requested) {
    G3AR_CHECK_ARG(id < plan.chunks.size(), "chunk {} does not exist: the plan has chunks 0-{}", id,
                   plan.chunks.size() - 1);
  }
  summary.requested = requested.size();

  // Predicts `chunks` that have no valid prediction yet, saving each as it finishes.
  std::vector<std::unique_ptr<Backbone>> owned;
  std::vector<Backbone*> devices = external_backbones_;
  const auto predict = [&](const std::vector<Chunk>& chunks) {
    const std::vector<chunk_t> present = workspace_.PredictedChunks(fingerprint);
    const std::set<chunk_t> done(present.begin(), present.end());
    std::vector<Chunk> todo;
    for (const Chunk& chunk : chunks) {
      if (done.count(chunk.chunk_id)) {
        ++summary.reused;
      } else {
        todo.push_back(chunk);
      }
    }
    if (todo.empty()) return;
    if (devices.empty()) {
      const int workers = options_.backbone.num_workers == -1 ? ResolveNumThreads(options_.num_threads)
                                                              : options_.backbone.num_workers;
      Graph();  // the classical backbone and the simulated one's survey check read it
      owned = MakeBackbones(std::min<size_t>(static_cast<size_t>(workers), todo.size()));
      for (const auto& backbone : owned) devices.push_back(backbone.get());
    }
    LogInfo("infer: {} chunks with {} on {} worker(s); {} already predicted", todo.size(), devices.front()->Name(),
            devices.size(), summary.reused);
    const ChunkScheduler scheduler(devices, options_.backbone.scheduler);
    const std::string backbone_name = devices.front()->Name();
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
    ChunkRunResult run = scheduler.Run(images, todo, save, control);
    for (const ChunkRunRecord& run_record : run.records) {
      if (!run_record.succeeded) continue;
      auto record = workspace_.ReadPredictionRecord(run_record.chunk_id);
      if (!record) continue;
      record->seconds = run_record.seconds;
      record->attempts = run_record.attempts;
      record->device = run_record.device;
      workspace_.WritePredictionRecord(run_record.chunk_id, *record);
      ++summary.inferred;
    }
    summary.failed.insert(summary.failed.end(), run.failed.begin(), run.failed.end());
    summary.cancelled.insert(summary.cancelled.end(), run.cancelled.begin(), run.cancelled.end());
    summary.records.insert(summary.records.end(), run.records.begin(), run.records.end());
  };
  std::vector<Chunk> requested_chunks;
  for (chunk_t id : requested) requested_chunks.push_back(plan.chunks[id]);
  predict(requested_chunks);

  // Rescue, after a pass over the whole plan: the images no prediction registered.
  if (chunk_ids.empty() && options_.backbone.rescue && !Cancelled() && summary.cancelled.empty()) {
    std::optional<std::vector<Chunk>> rescue = RescueChunks(fingerprint);
    if (!rescue) {
      std::vector<uint8_t> registered(images.NumImages(), 0);
      for (chunk_t id : workspace_.PredictedChunks(fingerprint)) {
        if (id >= plan.chunks.size()) continue;
        const auto record = workspace_.ReadPredictionRecord(id);
        for (image_t image : record->registered) {
          if (image < registered.size()) registered[image] = 1;
        }
      }
      // Images stranded in a graph component too small to align with anything are lost too.
      std::map<uint32_t, size_t> component_size;
      for (size_t k = 0; k < plan.chunks.size(); ++k) component_size[plan.stats[k].component] += plan.chunks[k].core_images.size();
      size_t largest = 0;
      for (const auto& [component, size] : component_size) largest = std::max(largest, size);
      const size_t min_component = static_cast<size_t>(options_.backbone.rescue_min_component);
      size_t stranded = 0;
      for (size_t k = 0; k < plan.chunks.size(); ++k) {
        if (largest < min_component || component_size[plan.stats[k].component] >= min_component) continue;
        for (image_t image : plan.chunks[k].core_images) {
          stranded += registered[image];
          registered[image] = 0;
        }
      }
      if (stranded > 0) {
        LogInfo("infer: {} images are alone in proximity-graph components of fewer than {} images", stranded,
                min_component);
      }
      rescue = PlanRescueChunks(images, Graph(), registered, options_.backbone.rescue_anchors,
                                options_.chunking.chunk_budget, static_cast<chunk_t>(plan.chunks.size()),
                                options_.backbone.rescue_context);
      WriteRescuePlan(workspace_.RescuePlanPath(), fingerprint, *rescue);
      if (!rescue->empty()) {
        size_t lost = 0;
        for (const Chunk& chunk : *rescue) lost += chunk.core_images.size();
        LogInfo("infer: {} images no prediction registered; {} rescue chunks with registered neighbours", lost,
                rescue->size());
      }
    }
    for (const Chunk& chunk : *rescue) {
      summary.rescue_chunks.push_back(chunk.chunk_id);
      summary.rescue_images += chunk.core_images.size();
    }
    predict(*rescue);
  }

  const std::vector<chunk_t> now_present = workspace_.PredictedChunks(fingerprint);
  const std::set<chunk_t> have(now_present.begin(), now_present.end());
  for (const Chunk& chunk : plan.chunks) {
    if (!have.count(chunk.chunk_id)) summary.missing.push_back(chunk.chunk_id);
  }
  summary.seconds = Since(start);
  if (summary.missing.empty() || (chunk_ids.empty() && summary.cancelled.empty())) {
    // Every planned chunk was predicted or tried: the stage is done.
    const auto record = workspace_.ReadRecord(Stage::kInfer);
    if (!record || record->fingerprint != fingerprint || summary.inferred > 0) {
      workspace_.WriteRecord(Stage::kInfer, {fingerprint, summary.seconds, PeakResidentBytes(), NowUtc()});
    }
  }
  if (!summary.failed.empty()) {
    LogWarning("infer: chunks {} failed; the merge goes on without them (rerun to retry)",
               fmt::join(summary.failed, ","));
  }
  RecordStage(Stage::kInfer, summary.inferred == 0 && summary.failed.empty(), summary.seconds);
  return summary;
}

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
  const fs::path folder = workspace_.StageFolder(Stage::kMerge);
  const auto record = workspace_.ReadRecord(Stage::kMerge);
  const bool reused = record && record->fingerprint == fingerprint && fs::exists(workspace_.ReconstructionPath()) &&
                      fs::exists(folder / "merge.json");
  if (reused) {
    MergeResult merge;
    merge.reconstruction = Reconstruction::Load(workspace_.ReconstructionPath());
    ReadMergeReport(folder / "merge.json", &merge);
    state_->merge = std::move(merge);
  } else {
    workspace_.ForgetRecord(Stage::kMerge);
    G3AR_CHECK_ARG(!present.empty(), "merge: no chunk has a prediction in {} (run `g3ar infer` first)",
                   workspace_.StageFolder(Stage::kInfer).string());
    MergeResult merge;
    merge.num_images = images.NumImages();
    // The planned chunks and the rescue chunks; a rescued image's core moves to its rescue chunk
    // (so its pose comes from there, the planned chunk having not registered it).
    std::vector<Chunk> chunks = plan.chunks;
    size_t num_planned = chunks.size();
    {
      std::vector<int> core_of(images.NumImages(), -1);
      for (const Chunk& chunk : chunks) {
        for (image_t image : chunk.core_images) core_of[image] = static_cast<int>(chunk.chunk_id);
      }
      const std::set<chunk_t> available(present.begin(), present.end());
      for (Chunk rescue : RescueChunks(infer_fingerprint).value_or(std::vector<Chunk>())) {
        if (!available.count(rescue.chunk_id)) continue;
        std::vector<image_t> core;
        for (image_t image : rescue.core_images) {
          const int owner = core_of[image];
          std::vector<image_t>& owner_core = chunks[owner].core_images;
          // A planned chunk may lose its last core image (an image stranded alone in its own
          // chunk, or a one-image chunk that failed): it is then left out of the merge, and
          // reported as missing when it has no prediction. A rescue chunk keeps its core.
          if (owner_core.size() <= 1 && static_cast<size_t>(owner) >= num_planned) continue;
          owner_core.erase(std::find(owner_core.begin(), owner_core.end(), image));
          core.push_back(image);
        }
        if (core.empty()) continue;
        rescue.core_images = core;
        for (image_t image : core) core_of[image] = static_cast<int>(chunks.size());
        merge.rescue_chunks.push_back(rescue.chunk_id);
        chunks.push_back(std::move(rescue));
      }
    }
    // Planned chunks whose every core image moved to a rescue chunk take no part in the merge.
    std::set<chunk_t> superseded;
    std::vector<chunk_t> superseded_missing;  // planned, without a prediction
    {
      std::vector<Chunk> kept;
      size_t kept_planned = 0;
      for (size_t k = 0; k < chunks.size(); ++k) {
        if (chunks[k].core_images.empty()) {
          superseded.insert(chunks[k].chunk_id);
          if (k < num_planned && std::find(present.begin(), present.end(), chunks[k].chunk_id) == present.end()) {
            superseded_missing.push_back(chunks[k].chunk_id);
          }
          continue;
        }
        kept_planned += k < num_planned;
        kept.push_back(std::move(chunks[k]));
      }
      chunks = std::move(kept);
      num_planned = kept_planned;
    }
    std::map<chunk_t, size_t> index_of;
    for (size_t k = 0; k < chunks.size(); ++k) index_of[chunks[k].chunk_id] = k;
    const ChunkGraph chunk_graph(chunks, graph.graph);
    // Pass 1: every prediction without its rasters (poses, intrinsics, registration), checked;
    // only the files' indexes are read. Rasters are read (and checked) where they are used.
    std::vector<ChunkPrediction> light;
    std::set<chunk_t> usable;
    size_t point_budget = 0;
    {
      ProgressReporter progress("read predictions", present.size());
      for (chunk_t id : present) {
        if (superseded.count(id)) {
          progress.Advance();
          continue;
        }
        try {
          ChunkPrediction prediction = ChunkPrediction::Load(workspace_.PredictionPath(id), std::set<image_t>());
          G3AR_CHECK_ARG(prediction.chunk_id == id, "the file holds chunk {}", prediction.chunk_id);
          G3AR_CHECK_ARG(index_of.count(id), "chunk {} is neither planned nor a rescue chunk", id);
          CheckPredictionForChunk(prediction, chunks[index_of[id]]);
          for (const ImagePrediction& image : prediction.images) {
            if (image.registered) point_budget += PointBudgetOf(image, prediction);
          }
          light.push_back(std::move(prediction));
          usable.insert(id);
        } catch (const std::exception& error) {
          merge.rejected_predictions.emplace_back(id, error.what());
          LogWarning("merge: prediction of chunk {} set aside: {}", id, error.what());
        }
        progress.Advance();
      }
      progress.Finish();
    }
    for (const Chunk& chunk : chunks) {
      if (!usable.count(chunk.chunk_id)) merge.missing_chunks.push_back(chunk.chunk_id);
    }
    for (chunk_t id : superseded_missing) merge.missing_chunks.push_back(id);
    std::sort(merge.missing_chunks.begin(), merge.missing_chunks.end());
    if (!merge.missing_chunks.empty()) {
      LogWarning("merge: {} of {} chunks have no usable prediction ({}); their images are placed only where "
                 "other chunks hold them", merge.missing_chunks.size(), chunks.size() + superseded_missing.size(),
                 fmt::join(merge.missing_chunks, ","));
    }

    // The alignment forest spans the chunks with a usable prediction: the planned ones as the
    // topology builds it (so the tree routes around a chunk that failed wherever the chunk graph
    // still connects the others), each rescue chunk a leaf hanging from the usable planned chunk
    // it shares most with (highest eta).
    AlignmentForest forest;
    std::vector<uint32_t> planned_usable;
    for (uint32_t k = 0; k < num_planned; ++k) {
      if (usable.count(chunks[k].chunk_id)) planned_usable.push_back(k);
    }
    if (chunks.size() == num_planned && planned_usable.size() == num_planned) {
      forest = BuildAlignmentForest(chunk_graph, options_.merge.topology);
    } else {
      std::vector<Chunk> planned;
      for (uint32_t k : planned_usable) planned.push_back(chunks[k]);
      const AlignmentForest planned_forest =
          BuildAlignmentForest(ChunkGraph(planned, graph.graph), options_.merge.topology);
      std::vector<uint32_t> edges;
      for (size_t j = 0; j < planned_usable.size(); ++j) {
        if (planned_forest.parent[j] < 0) continue;
        const int edge = chunk_graph.FindEdge(planned_usable[j], planned_usable[planned_forest.parent[j]]);
        if (edge < 0) {
          G3AR_THROW_RUNTIME("merge: the chunk graph lacks tree edge {} - {}", chunks[planned_usable[j]].chunk_id,
                             chunks[planned_usable[planned_forest.parent[j]]].chunk_id);
        }
        edges.push_back(static_cast<uint32_t>(edge));
      }
      for (uint32_t k = static_cast<uint32_t>(num_planned); k < chunks.size(); ++k) {
        if (!usable.count(chunks[k].chunk_id)) continue;
        int best = -1;
        for (uint32_t e : chunk_graph.IncidentEdges(k)) {
          const ChunkGraphEdge& edge = chunk_graph.edges()[e];
          const uint32_t other = edge.chunk_index1 == k ? edge.chunk_index2 : edge.chunk_index1;
          if (other >= num_planned || !usable.count(chunks[other].chunk_id)) continue;
          if (best < 0 || edge.eta > chunk_graph.edges()[best].eta) best = static_cast<int>(e);
        }
        if (best >= 0) edges.push_back(static_cast<uint32_t>(best));
      }
      forest = RootForestAtCenters(chunk_graph, edges);
    }

    // Pass 2: the tree edges' alignments, each chunk loaded with the rasters of the images it
    // shares along its tree edges; parents stay cached while their children are aligned.
    ChunkAssemblerOptions assembler_options = options_.merge.assembler;
    if (assembler_options.num_threads == -1) assembler_options.num_threads = options_.num_threads;
    const ChunkAssembler assembler(assembler_options);
    std::vector<std::set<image_t>> shared(chunks.size());
    std::vector<uint32_t> children;
    for (uint32_t chunk : forest.order) {
      if (forest.parent[chunk] < 0) continue;
      children.push_back(chunk);
      const ChunkGraphEdge& edge = chunk_graph.edges()[forest.parent_edge[chunk]];
      shared[chunk].insert(edge.shared_images.begin(), edge.shared_images.end());
      shared[forest.parent[chunk]].insert(edge.shared_images.begin(), edge.shared_images.end());
    }
    // Pose-graph refinement: every other adjacent pair in a tree is aligned too (loop edges).
    std::vector<uint32_t> loop_edges;
    if (assembler_options.pose_graph.enabled) loop_edges = ChunkAssembler::LoopEdges(chunk_graph, forest);
    for (uint32_t e : loop_edges) {
      const ChunkGraphEdge& edge = chunk_graph.edges()[e];
      for (uint32_t end : {edge.chunk_index1, edge.chunk_index2}) {
        shared[end].insert(edge.shared_images.begin(), edge.shared_images.end());
      }
    }
    // A prediction whose rasters turn out damaged here is set aside as a whole (as in pass 1).
    const auto set_aside = [&](chunk_t id, const std::string& reason) {
      merge.rejected_predictions.emplace_back(id, reason);
      LogWarning("merge: prediction of chunk {} set aside: {}", id, reason);
      usable.erase(id);
      light.erase(std::remove_if(light.begin(), light.end(),
                                 [id](const ChunkPrediction& prediction) { return prediction.chunk_id == id; }),
                  light.end());
      merge.missing_chunks.insert(
          std::upper_bound(merge.missing_chunks.begin(), merge.missing_chunks.end(), id), id);
    };
    std::map<chunk_t, std::shared_ptr<const ChunkPrediction>> cache;
    std::vector<chunk_t> cache_order;
    const auto load = [&](uint32_t index) -> std::shared_ptr<const ChunkPrediction> {
      const chunk_t id = chunk_graph.chunk_ids()[index];
      if (!usable.count(id)) return nullptr;
      auto it = cache.find(id);
      if (it != cache.end()) return it->second;
      std::shared_ptr<ChunkPrediction> prediction;
      try {
        prediction = std::make_shared<ChunkPrediction>(ChunkPrediction::Load(workspace_.PredictionPath(id), shared[index]));
      } catch (const std::exception& error) {
        set_aside(id, error.what());
        return nullptr;
      }
      if (cache_order.size() >= 3) {
        cache.erase(cache_order.front());
        cache_order.erase(cache_order.begin());
      }
      cache[id] = prediction;
      cache_order.push_back(id);
      return prediction;
    };
    std::vector<EdgeAlignment> alignments, loop_alignments;
    {
      // (parent index, child index, chunk-graph edge): the tree's edges, then the loop edges.
      std::vector<std::array<uint32_t, 3>> to_align;
      for (uint32_t child_index : children) {
        to_align.push_back({static_cast<uint32_t>(forest.parent[child_index]), child_index,
                            static_cast<uint32_t>(forest.parent_edge[child_index])});
      }
      for (uint32_t e : loop_edges) {
        to_align.push_back({chunk_graph.edges()[e].chunk_index1, chunk_graph.edges()[e].chunk_index2, e});
      }
      ProgressReporter progress("align chunks", to_align.size());
      for (const auto& [parent_index, child_index, edge_index] : to_align) {
        const ChunkGraphEdge& edge = chunk_graph.edges()[edge_index];
        // Neither end is read when the other has no prediction.
        const bool both = usable.count(chunk_graph.chunk_ids()[parent_index]) &&
                          usable.count(chunk_graph.chunk_ids()[child_index]);
        const auto parent = both ? load(parent_index) : nullptr;
        const auto child = parent ? load(child_index) : nullptr;
        EdgeAlignment alignment;
        if (child && parent) {
          alignment = assembler.AlignPair(*child, *parent, edge.shared_images);
        } else {
          alignment.parent_chunk = chunk_graph.chunk_ids()[parent_index];
          alignment.child_chunk = chunk_graph.chunk_ids()[child_index];
          alignment.shared_images = edge.shared_images.size();
          alignment.status = AlignmentStatus::kMissingPrediction;
          alignment.message = fmt::format("no prediction for chunk {}", usable.count(alignment.parent_chunk)
                                                                            ? alignment.child_chunk
                                                                            : alignment.parent_chunk);
        }
        alignment.graph_edge = static_cast<int>(edge_index);
        (alignments.size() < children.size() ? alignments : loop_alignments).push_back(std::move(alignment));
        progress.Advance();
      }
      progress.Finish();
    }
    cache.clear();

    // Pass 3: cameras along the trees, then each placed chunk's points, one chunk at a time.
    ChunkAssemblerOptions compose_options = assembler_options;
    compose_options.merge_points = false;
    AssemblyResult assembly =
        ChunkAssembler(compose_options)
            .Compose(chunks, chunk_graph, forest, light, std::move(alignments), std::move(loop_alignments));
    light.clear();
    merge.reconstruction = std::move(assembly.reconstruction);
    merge.alignments = std::move(assembly.alignments);
    merge.loop_alignments = std::move(assembly.loop_alignments);
    merge.pose_graph = assembly.pose_graph;
    merge.unplaced_images = std::move(assembly.unplaced_images);
    int stride = assembler_options.point_stride;
    while (point_budget / (static_cast<size_t>(stride) * stride) > options_.merge.max_points) ++stride;
    merge.point_stride = stride;
    if (assembler_options.merge_points) {
      ProgressReporter progress("merge points", chunks.size());
      for (uint32_t k = 0; k < chunks.size(); ++k) {
        const chunk_t id = chunk_graph.chunk_ids()[k];
        if (usable.count(id) && assembly.world_from_chunk[k].has_value()) {
          try {
            const ChunkPrediction prediction = ChunkPrediction::Load(workspace_.PredictionPath(id));
            assembler.AppendPoints(&merge.reconstruction, prediction, *assembly.world_from_chunk[k], stride,
                                   SparseColorFromImages(images));
          } catch (const std::exception& error) {
            // Its cameras are placed (their fields and the shared rasters were sound); its
            // points are left out, and said so.
            merge.rejected_predictions.emplace_back(id, fmt::format("points left out: {}", error.what()));
            LogWarning("merge: points of chunk {} left out: {}", id, error.what());
          }
        }
        progress.Advance();
      }
      progress.Finish();
    }
    if (options_.merge.georeference) {
      merge.georeference = Georeference(&merge.reconstruction, images, options_.merge.georeference_options);
    }
    merge.reconstruction.Save(workspace_.ReconstructionPath());
    WriteMergeReport(folder / "merge.json", merge);
    workspace_.WriteRecord(Stage::kMerge, {fingerprint, Since(start), PeakResidentBytes(), NowUtc()});
    state_->merge = std::move(merge);
  }
  const MergeResult& merge = *state_->merge;
  LogInfo("merge: {} of {} images registered in {} components, {} points", merge.reconstruction.NumImages(),
          images.NumImages(), merge.reconstruction.components.size(), merge.reconstruction.NumPoints());
  state_->merge_fingerprint = fingerprint;
  RecordStage(Stage::kMerge, reused, Since(start));
  return merge;
}

void Pipeline::Forget(Stage stage) {
  for (int s = static_cast<int>(stage); s < kNumStages; ++s) workspace_.ForgetRecord(static_cast<Stage>(s));
  if (stage <= Stage::kImages) state_->images.reset();
  if (stage <= Stage::kGraph) state_->graph.reset();
  if (stage <= Stage::kChunks) state_->plan.reset();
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

fs::path Pipeline::Export(ExportFormat format, const fs::path& out, std::optional<uint32_t> component,
                          const PointExportOptions& points) {
  const MergeResult& merge = Merge();
  const ImageCollection& images = Images();
  const uint32_t chosen = component.value_or(merge.LargestComponent());
  G3AR_CHECK_ARG(chosen < merge.reconstruction.components.size(), "component {} does not exist (the model has {})",
                 chosen, merge.reconstruction.components.size());
  switch (format) {
    case ExportFormat::kColmapText:
    case ExportFormat::kColmapBinary:
      ExportColmapModel(out, merge.reconstruction, images,
                        format == ExportFormat::kColmapText ? ColmapFormat::kText : ColmapFormat::kBinary, chosen);
      break;
    case ExportFormat::kPly: {
      PointCloudExportOptions options;
      options.min_confidence = points.min_confidence;
      options.voxel_size = points.voxel_size;
      options.component = chosen;
      if (out.has_parent_path()) fs::create_directories(out.parent_path());
      WritePly(out, ExportPointCloud(merge.reconstruction, options));
      break;
    }
    case ExportFormat::kNerfstudio:
      if (out.has_parent_path()) fs::create_directories(out.parent_path());
      WriteNerfstudioTransforms(out, merge.reconstruction, images, chosen);
      break;
  }
  return out;
}

EvaluationResult Pipeline::Evaluate(const fs::path& gt_folder) {
  const EvaluationResult result = EvaluateAgainstGroundTruth(Merge().reconstruction, Images(), gt_folder);
  nlohmann::json json = nlohmann::json::parse(PoseEvaluationToJson(result.poses, result.chamfer));
  json["ground_truth"] = fs::absolute(gt_folder).lexically_normal().string();
  json["extent"] = result.extent;
  json["ate_relative"] = result.ate_relative;
  json["reference_unmatched"] = result.reference_unmatched;
  fs::create_directories(workspace_.EvalFolder());
  WriteTextFile(workspace_.EvalFolder() / "metrics.json", json.dump(2) + "\n");
  return result;
}

std::string Pipeline::WriteSummary() const {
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
  if (state_->merge) {
    const MergeResult& merge = *state_->merge;
    json["registered"] = merge.reconstruction.NumImages();
    json["components"] = merge.reconstruction.components.size();
    json["points"] = merge.reconstruction.NumPoints();
    json["missing_chunks"] = merge.missing_chunks;
    size_t failed = 0;
    for (const EdgeAlignment& alignment : merge.alignments) failed += !alignment.ok();
    json["failed_alignments"] = failed;
  }
  const std::string text = json.dump(2);
  WriteTextFile(workspace_.SummaryPath(), text + "\n");
  return text;
}

}  // namespace g3ar
