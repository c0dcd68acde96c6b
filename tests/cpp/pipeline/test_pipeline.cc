// The pipeline: options round-trip through JSON, workspace records, reconstruction files, and
// end to end on the tiny synthetic survey with the simulated backbone: stage reuse, an inference
// cancelled after two chunks and resumed (no chunk predicted twice, the same result as one
// uninterrupted run), a subset of chunks, and the merge reporting missing chunks.
#include <algorithm>
#include <atomic>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <stdexcept>

#include <catch2/catch.hpp>
#include <opencv2/imgcodecs.hpp>

#include "g3ar/core/binary_io.h"
#include "g3ar/io/colmap_text.h"
#include "g3ar/pipeline/command_line.h"
#include "g3ar/pipeline/pipeline.h"
#include "g3ar/pipeline/workspace.h"
#include "g3ar/synth/simulated_backbone.h"
#include "g3ar/synth/survey.h"
#include "test_utils.h"

using namespace g3ar;
namespace fs = std::filesystem;

TEST_CASE("pipeline options round-trip through JSON, presets differ, typos are named") {
  PipelineOptions options = PipelineOptions::Preset("wide-retrieval");
  REQUIRE(options.graph.retrieval.k == 300);
  REQUIRE(options.graph.retrieval.keep == 40);
  options.backbone.spec = "simulated:vggt";
  options.backbone.classical.mapper.min_init_inliers = 77;
  options.graph.verification.min_weight = 42.0;
  options.merge.topology = AlignmentTopology::kTemporalChain;
  options.merge.assembler.sim3.kernel = RobustKernel::kCauchy;
  options.retrieval.method = RetrievalMethod::kGps;
  options.images.extensions = {".jpg"};
  const std::string json = options.ToJson();
  const PipelineOptions back = PipelineOptions::FromJson(json);
  REQUIRE(back.ToJson() == json);
  REQUIRE(back.backbone.spec == "simulated:vggt");
  REQUIRE(back.backbone.Kind() == "simulated");
  REQUIRE(back.backbone.Argument() == "vggt");
  REQUIRE(back.backbone.classical.mapper.min_init_inliers == 77);
  REQUIRE(back.graph.verification.min_weight == 42.0);
  REQUIRE(back.merge.topology == AlignmentTopology::kTemporalChain);
  REQUIRE(back.merge.assembler.sim3.kernel == RobustKernel::kCauchy);
  REQUIRE(back.retrieval.method == RetrievalMethod::kGps);
  REQUIRE(back.images.extensions == std::vector<std::string>{".jpg"});
  // Fields left out keep their defaults; an unset optional stays unset.
  const PipelineOptions partial = PipelineOptions::FromJson(R"({"chunking": {"partition_budget": 40}})");
  REQUIRE(partial.chunking.partition_budget == 40);
  REQUIRE(partial.chunking.chunk_budget == 95);
  REQUIRE_FALSE(partial.graph.verification.min_weight.has_value());
  REQUIRE(PipelineOptions::Preset("fast").features.max_image_size < PipelineOptions::Preset("paper").features.max_image_size);
  // Over a base (a preset), the fields left out keep the base's values, object by object.
  const PipelineOptions fast = PipelineOptions::Preset("fast");
  const PipelineOptions over_fast =
      PipelineOptions::FromJson(R"({"graph": {"propagation": true}, "features": {"max_features": 512}})", fast);
  REQUIRE(over_fast.preset == "fast");
  REQUIRE(over_fast.graph.propagation);
  REQUIRE_FALSE(fast.graph.propagation);
  REQUIRE(over_fast.graph.temporal_window == fast.graph.temporal_window);
  REQUIRE(over_fast.graph.temporal_window != PipelineOptions().graph.temporal_window);
  REQUIRE(over_fast.features.max_features == 512);
  REQUIRE(over_fast.features.first_octave == 0);
  REQUIRE(over_fast.features.max_image_size == fast.features.max_image_size);
  REQUIRE(over_fast.ToJson() != fast.ToJson());
  REQUIRE(PipelineOptions::FromJson("{}", fast).ToJson() == fast.ToJson());
  REQUIRE_THROWS_WITH(PipelineOptions::FromJson(R"({"graph": {"retrieval": {"kk": 3}}})"),
                      Catch::Contains("graph.retrieval.kk"));
  // A value of the wrong type names its key instead of being truncated, wrapped or dropped.
  REQUIRE_THROWS_WITH(PipelineOptions::FromJson(R"({"chunking": {"partition_budget": "many"}})"),
                      Catch::Contains("'chunking.partition_budget' must be a whole number"));
  REQUIRE_THROWS_WITH(PipelineOptions::FromJson(R"({"chunking": {"partition_budget": 95.7}})"),
                      Catch::Contains("'chunking.partition_budget' must be a whole number"));
  REQUIRE_THROWS_WITH(PipelineOptions::FromJson(R"({"chunking": {"chunk_budget": 1e30}})"),
                      Catch::Contains("'chunking.chunk_budget' must be a whole number (32-bit), got 1e+30"));
  REQUIRE_THROWS_WITH(PipelineOptions::FromJson(R"({"chunking": {"chunk_budget": null}})"),
                      Catch::Contains("got null"));
  REQUIRE_THROWS_WITH(PipelineOptions::FromJson(R"({"merge": {"max_points": -1}})"),
                      Catch::Contains("'merge.max_points' must be a whole number >= 0"));
  REQUIRE_THROWS_WITH(PipelineOptions::FromJson(R"({"graph": {"propagation": 1}})"),
                      Catch::Contains("'graph.propagation' must be true or false"));
  REQUIRE_THROWS_WITH(PipelineOptions::FromJson(R"({"graph": 3})"), Catch::Contains("'graph' must be an object"));
  REQUIRE_THROWS_WITH(PipelineOptions::FromJson(R"({"chunking": {"overlap": -3}})"),
                      Catch::Contains("chunking.overlap must be in [0"));
  REQUIRE(PipelineOptions::FromJson(R"({"chunking": {"partition_budget": 60.0}})").chunking.partition_budget == 60);
  REQUIRE_THROWS_WITH(PipelineOptions::FromJson("{not json"), Catch::Contains("not valid JSON"));
  REQUIRE_THROWS_WITH(PipelineOptions::FromJson(R"({"merge": {"topology": "ring"}})"), Catch::Contains("ring"));
  REQUIRE_THROWS_WITH(PipelineOptions::Preset("slow"), Catch::Contains("fast | paper | wide-retrieval"));
  PipelineOptions bad;
  bad.backbone.spec = "torchscript";
  REQUIRE_THROWS_WITH(bad.Check(), Catch::Contains("torchscript:FILE"));
}

TEST_CASE("fingerprints, stage records and prediction sidecars") {
  REQUIRE(Fingerprint({"ab", "c"}) != Fingerprint({"a", "bc"}));
  REQUIRE(Fingerprint({"ab", "c"}) == Fingerprint({"ab", "c"}));
  REQUIRE(Fingerprint({"x"}).size() == 16);
  const Workspace workspace(testing::FreshTempDir("workspace_records"));
  REQUIRE_FALSE(workspace.ReadRecord(Stage::kGraph).has_value());
  workspace.WriteRecord(Stage::kGraph, {"00ff", 12.5, 1234, "2026-01-01T00:00:00Z"});
  const StageRecord record = *workspace.ReadRecord(Stage::kGraph);
  REQUIRE(record.fingerprint == "00ff");
  REQUIRE(record.seconds == 12.5);
  REQUIRE(record.peak_rss_bytes == 1234);
  REQUIRE(record.finished_at == "2026-01-01T00:00:00Z");
  // Only predictions whose sidecar carries the fingerprint count.
  fs::create_directories(workspace.StageFolder(Stage::kInfer));
  for (chunk_t id : {3u, 1u, 7u}) {
    std::ofstream(workspace.PredictionPath(id)) << "x";
    PredictionRecord sidecar;
    sidecar.fingerprint = id == 7 ? "old" : "new";
    sidecar.seconds = id;
    workspace.WritePredictionRecord(id, sidecar);
  }
  std::ofstream(workspace.PredictionPath(9)) << "no sidecar";
  REQUIRE(workspace.PredictedChunks("new") == std::vector<chunk_t>{1, 3});
  REQUIRE(workspace.PredictedChunks("old") == std::vector<chunk_t>{7});
  REQUIRE(workspace.ReadPredictionRecord(3)->seconds == 3.0);
  workspace.ForgetRecord(Stage::kInfer);
  REQUIRE(workspace.PredictedChunks("new").empty());
  REQUIRE(StageFromName("chunk") == Stage::kChunks);
  REQUIRE_THROWS_WITH(StageFromName("render"), Catch::Contains("images | graph | chunk | infer | merge"));
}

TEST_CASE("a reconstruction file round-trips every field and rejects damage") {
  std::mt19937_64 rng(5);
  Reconstruction model;
  for (image_t id : {2u, 5u, 9u}) {
    RegisteredImage image;
    image.image_id = id;
    image.camera = Camera::FromFieldOfView(640, 480, 60.0 + id);
    image.camera.camera_id = id;
    image.camera.k1 = 0.01 * id;
    image.camera.convention = id == 5 ? PixelConvention::kHalfCenters : PixelConvention::kIntegerCenters;
    image.cam_from_world = Rigid3d(testing::RandomRotation(rng), Eigen::Vector3d::Random());
    image.source_chunk = id / 3;
    image.component = id == 9 ? 1 : 0;
    model.images.push_back(image);
  }
  model.components = {{0, {0, 1}, 2}, {3, {3}, 1}};
  model.points = decltype(model.points)::Random(4, 3);
  model.colors.resize(4, 3);
  model.colors << 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12;
  model.point_confidence = Eigen::VectorXf::Random(4);
  model.point_image = {2, 2, 5, 9};
  model.point_component = {0, 0, 0, 1};
  for (uint32_t p = 0; p < 2; ++p) {
    SparsePoint point;
    point.position = Eigen::Vector3d::Random();
    point.color = {static_cast<uint8_t>(p), 9, 250};
    point.error_px = 0.5 + p;
    point.component = 0;
    point.track = p == 0 ? std::vector<PointObservation>{{2, 7, {1.5f, 2.5f}}, {5, 0, {3.25f, 4.0f}}}
                         : std::vector<PointObservation>{{5, 3, {10.f, 20.f}}, {2, 4, {11.f, 21.f}}};
    model.sparse_points.push_back(point);
  }
  const fs::path path = testing::FreshTempDir("reconstruction_file") / "model.g3r";
  model.Save(path);
  const Reconstruction back = Reconstruction::Load(path);
  REQUIRE(back.images.size() == 3);
  for (size_t k = 0; k < 3; ++k) {
    const RegisteredImage &a = model.images[k], &b = back.images[k];
    REQUIRE(b.image_id == a.image_id);
    REQUIRE(b.camera.camera_id == a.camera.camera_id);
    REQUIRE(b.camera.width == a.camera.width);
    REQUIRE(b.camera.height == a.camera.height);
    REQUIRE(b.camera.K() == a.camera.K());
    REQUIRE(b.camera.k1 == a.camera.k1);
    REQUIRE(b.camera.k2 == a.camera.k2);
    REQUIRE(b.camera.convention == a.camera.convention);
    REQUIRE(b.cam_from_world.rotation.coeffs() == a.cam_from_world.rotation.coeffs());
    REQUIRE(b.cam_from_world.translation == a.cam_from_world.translation);
    REQUIRE(b.source_chunk == a.source_chunk);
    REQUIRE(b.component == a.component);
  }
  REQUIRE(back.components.size() == 2);
  REQUIRE(back.components[1].reference_chunk == 3);
  REQUIRE(back.components[0].chunks == std::vector<chunk_t>{0, 1});
  REQUIRE(back.components[0].num_images == 2);
  REQUIRE(back.points == model.points);
  REQUIRE(back.colors == model.colors);
  REQUIRE(back.point_confidence == model.point_confidence);
  REQUIRE(back.point_image == model.point_image);
  REQUIRE(back.point_component == model.point_component);
  REQUIRE(back.sparse_points.size() == model.sparse_points.size());
  for (size_t p = 0; p < model.sparse_points.size(); ++p) {
    const SparsePoint &a = model.sparse_points[p], &b = back.sparse_points[p];
    REQUIRE(b.position == a.position);
    REQUIRE(b.color == a.color);
    REQUIRE(b.error_px == a.error_px);
    REQUIRE(b.component == a.component);
    REQUIRE(b.track.size() == a.track.size());
    for (size_t e = 0; e < a.track.size(); ++e) {
      REQUIRE(b.track[e].image_id == a.track[e].image_id);
      REQUIRE(b.track[e].keypoint == a.track[e].keypoint);
      REQUIRE(b.track[e].pixel == a.track[e].pixel);
    }
  }
  // A model whose arrays disagree is refused before it is written; a damaged file is named.
  Reconstruction broken = model;
  broken.point_image.pop_back();
  REQUIRE_THROWS_WITH(broken.Save(path), Catch::Contains("4 points but"));
  // A track through an image of another component (or none) is refused.
  broken = model;
  broken.sparse_points[0].track[1].image_id = 9;
  REQUIRE_THROWS_WITH(broken.Save(path), Catch::Contains("not registered in its component 0"));
  broken.sparse_points[0].track.pop_back();
  REQUIRE_THROWS_WITH(broken.Save(path), Catch::Contains("a track of 1 images"));
  fs::resize_file(path, fs::file_size(path) - 5);
  REQUIRE_THROWS_WITH(Reconstruction::Load(path), Catch::Contains("model.g3r"));
}

TEST_CASE("chunk lists parse ids and ranges") {
  REQUIRE(ParseChunkList("3,7-9") == std::vector<uint32_t>{3, 7, 8, 9});
  REQUIRE(ParseChunkList("0") == std::vector<uint32_t>{0});
  REQUIRE_THROWS_WITH(ParseChunkList("3,x"), Catch::Contains("'x'"));
  REQUIRE_THROWS_WITH(ParseChunkList("9-7"), Catch::Contains("9-7"));
  REQUIRE_THROWS_WITH(ParseChunkList("1,,2"), Catch::Contains("empty entry"));
  // Ids past 32 bits are refused, not wrapped (4294967297 was chunk 1), and a range is bounded.
  REQUIRE_THROWS_WITH(ParseChunkList("4294967297"), Catch::Contains("out of range"));
  REQUIRE_THROWS_WITH(ParseChunkList("0-4000000000"), Catch::Contains("at most 1000000 per range"));
  REQUIRE(ParseChunkList("4294967294") == std::vector<uint32_t>{4294967294u});
}

namespace {

// The tiny survey, rendered once for the tests below.
const fs::path& TinyDataset() {
  static const fs::path root = [] {
    const fs::path folder = testing::FreshTempDir("pipeline_tiny");
    SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 1)).WriteDataset(folder);
    return folder;
  }();
  return root;
}

PipelineOptions SimulatedOptions() {
  PipelineOptions options = PipelineOptions::Preset("fast");
  options.backbone.spec = "simulated:pi3";
  options.chunking.partition_budget = 18;  // several chunks of the 67 images
  options.chunking.chunk_budget = 26;
  options.merge.assembler.point_stride = 8;
  return options;
}

// A workspace whose features, graph and plan exist (built once, then copied: a copied workspace
// reuses them, as on another machine).
fs::path PreparedWorkspace(const std::string& name) {
  static const fs::path prepared = [] {
    const fs::path folder = testing::FreshTempDir("pipeline_prepared");
    Pipeline(folder, TinyDataset(), SimulatedOptions()).Plan();
    return folder;
  }();
  const fs::path folder = testing::FreshTempDir(name);
  fs::copy(prepared, folder, fs::copy_options::recursive | fs::copy_options::overwrite_existing);
  return folder;
}

// Wraps the simulated backbone: counts predictions per chunk and sets `cancel` after `stop_after`.
class CountingBackbone : public Backbone {
 public:
  CountingBackbone(std::unique_ptr<Backbone> inner, std::atomic<bool>* cancel, int stop_after)
      : inner_(std::move(inner)), cancel_(cancel), stop_after_(stop_after) {}
  std::string Name() const override { return inner_->Name(); }
  ChunkPrediction Predict(const ImageCollection& images, const Chunk& chunk) override {
    ChunkPrediction prediction = inner_->Predict(images, chunk);
    std::lock_guard<std::mutex> lock(mutex_);
    ++calls[chunk.chunk_id];
    if (cancel_ != nullptr && ++done_ == stop_after_) cancel_->store(true);
    return prediction;
  }
  std::map<chunk_t, int> calls;

 private:
  std::unique_ptr<Backbone> inner_;
  std::atomic<bool>* cancel_;
  int stop_after_;
  int done_ = 0;
  std::mutex mutex_;
};

std::unique_ptr<Backbone> Simulated() {
  return std::make_unique<SimulatedBackbone>(
      std::make_shared<const SyntheticSurvey>(SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 1))),
      SimulatedBackboneOptions::Preset("pi3"));
}

void RequireSameReconstruction(const Reconstruction& a, const Reconstruction& b) {
  REQUIRE(a.images.size() == b.images.size());
  for (size_t k = 0; k < a.images.size(); ++k) {
    REQUIRE(a.images[k].image_id == b.images[k].image_id);
    REQUIRE(a.images[k].source_chunk == b.images[k].source_chunk);
    REQUIRE((a.images[k].cam_from_world.translation - b.images[k].cam_from_world.translation).norm() < 1e-9);
    REQUIRE(a.images[k].cam_from_world.rotation.angularDistance(b.images[k].cam_from_world.rotation) < 1e-9);
  }
  REQUIRE(a.NumPoints() == b.NumPoints());
  REQUIRE((a.points - b.points).cwiseAbs().maxCoeff() < 1e-4f);
}

}  // namespace

TEST_CASE("end to end on tiny: stages are reused, an interrupted inference resumes to the same result") {
  const fs::path dataset = TinyDataset();
  const PipelineOptions options = SimulatedOptions();

  // One uninterrupted run: the reference.
  const fs::path straight_ws = PreparedWorkspace("pipeline_straight");
  Pipeline straight(straight_ws, dataset, options);
  const std::vector<StageRun> first = straight.Run();
  REQUIRE(first.size() == 5);
  for (size_t s = 0; s < 5; ++s) REQUIRE(first[s].reused == (s < 3));  // features, graph, plan copied
  const size_t num_chunks = straight.Plan().chunks.size();
  REQUIRE(num_chunks >= 4);
  const Reconstruction& reference = straight.Merge().reconstruction;
  REQUIRE(reference.NumImages() == 67);
  REQUIRE(straight.Merge().missing_chunks.empty());
  const std::vector<RegisteredImage> truth =
      SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 1)).GroundTruth(straight.Images());
  const PoseEvaluation evaluation = EvaluatePoses(reference, truth);
  REQUIRE(evaluation.coverage == 1.0);
  REQUIRE(evaluation.num_components == 1);
  REQUIRE(evaluation.ate_rmse < 1.0);  // metres, over a 240 m scene

  // The refinement's sparse points carry the photos' colours: each near its first observation's
  // full-resolution pixel (sampled at a quarter of the size), and not one flat colour.
  REQUIRE(reference.sparse_points.size() > 1000);
  {
    std::map<image_t, cv::Mat> decoded;
    std::set<std::array<uint8_t, 3>> distinct;
    double difference = 0;
    size_t samples = 0;
    for (size_t p = 0; p < reference.sparse_points.size(); p += 10) {
      const SparsePoint& point = reference.sparse_points[p];
      const PointObservation& observation = point.track.front();
      cv::Mat& bgr = decoded[observation.image_id];
      if (bgr.empty()) bgr = cv::imread(straight.Images().ImagePath(observation.image_id).string(), cv::IMREAD_COLOR);
      REQUIRE_FALSE(bgr.empty());
      const int x = std::clamp(static_cast<int>(std::lround(observation.pixel.x())), 0, bgr.cols - 1);
      const int y = std::clamp(static_cast<int>(std::lround(observation.pixel.y())), 0, bgr.rows - 1);
      const cv::Vec3b value = bgr.at<cv::Vec3b>(y, x);
      for (int c = 0; c < 3; ++c) difference += std::abs(static_cast<int>(point.color[c]) - value[2 - c]);
      distinct.insert(point.color);
      samples += 3;
    }
    CAPTURE(difference / static_cast<double>(samples), distinct.size());
    REQUIRE(difference / static_cast<double>(samples) < 25.0);
    REQUIRE(distinct.size() > 20);
  }

  // A second pipeline on the same workspace reuses every stage.
  Pipeline again = Pipeline::Open(straight_ws);
  for (const StageRun& run : again.Run()) REQUIRE(run.reused);
  RequireSameReconstruction(again.Merge().reconstruction, reference);

  // Interrupted after two chunks: they are kept, the others are reported as cancelled.
  const fs::path resumed_ws = PreparedWorkspace("pipeline_resumed");
  std::atomic<bool> cancel{false};
  CountingBackbone interrupted(Simulated(), &cancel, 2);
  {
    Pipeline pipeline(resumed_ws, dataset, options);
    pipeline.UseBackbones({&interrupted});
    pipeline.SetCancelFlag(&cancel);
    pipeline.Run();
    REQUIRE(pipeline.Cancelled());
    REQUIRE(pipeline.PredictedChunks().size() == 2);
    REQUIRE_FALSE(fs::exists(pipeline.workspace().ReconstructionPath()));
  }
  REQUIRE(interrupted.calls.size() == 2);
  // The rerun predicts only the rest, and the result equals the uninterrupted one.
  CountingBackbone rest(Simulated(), nullptr, 0);
  Pipeline resumed = Pipeline::Open(resumed_ws);
  resumed.UseBackbones({&rest});
  const std::vector<StageRun> second = resumed.Run();
  for (size_t s = 0; s < 3; ++s) REQUIRE(second[s].reused);
  REQUIRE(rest.calls.size() == num_chunks - 2);
  for (const auto& [chunk, count] : rest.calls) {
    REQUIRE(count == 1);
    REQUIRE(interrupted.calls.count(chunk) == 0);
  }
  RequireSameReconstruction(resumed.Merge().reconstruction, reference);

  // --from infer forgets the predictions (and the merge); the plan stays.
  resumed.Forget(Stage::kInfer);
  REQUIRE(resumed.PredictedChunks().empty());
  REQUIRE_FALSE(resumed.workspace().ReadRecord(Stage::kMerge).has_value());
  REQUIRE(resumed.workspace().ReadRecord(Stage::kChunks).has_value());
}

TEST_CASE("a subset of chunks, a merge that reports the missing ones, and clear errors") {
  const fs::path workspace = PreparedWorkspace("pipeline_subset");
  // The merge's own report of what is missing: the refinement would place the missing chunks'
  // images by PnP (tested in refine/), so it does not here.
  PipelineOptions options = SimulatedOptions();
  options.merge.refine.register_leftovers = false;
  Pipeline pipeline(workspace, TinyDataset(), options);
  const size_t num_chunks = pipeline.Plan().chunks.size();
  REQUIRE_THROWS_WITH(pipeline.Infer({static_cast<chunk_t>(num_chunks)}), Catch::Contains("does not exist"));
  const InferenceSummary summary = pipeline.Infer({0, 1});
  REQUIRE(summary.inferred == 2);
  REQUIRE(summary.missing.size() == num_chunks - 2);
  // Asking again predicts nothing.
  REQUIRE(pipeline.Infer({1}).reused == 1);
  const MergeResult& merge = pipeline.Merge();
  REQUIRE(merge.missing_chunks.size() == num_chunks - 2);
  REQUIRE(merge.reconstruction.NumImages() > 0);
  REQUIRE(merge.reconstruction.NumImages() < 67);
  for (const RegisteredImage& image : merge.reconstruction.images) REQUIRE(image.source_chunk <= 1);
  // A damaged prediction file is set aside with its reason, not a crash.
  Pipeline reopened = Pipeline::Open(workspace);
  fs::resize_file(reopened.workspace().PredictionPath(1), 100);
  const MergeResult& damaged = reopened.Merge();
  REQUIRE(damaged.rejected_predictions.size() == 1);
  REQUIRE(damaged.rejected_predictions[0].first == 1);
  REQUIRE(damaged.missing_chunks.size() == num_chunks - 1);
  // ... and out of every later stage's way: the next inference predicts it again.
  const fs::path aside = reopened.workspace().PredictionPath(1).string() + ".damaged";
  REQUIRE(fs::file_size(aside) == 100);
  REQUIRE_FALSE(fs::exists(reopened.workspace().PredictionPath(1)));
  REQUIRE(reopened.PredictedChunks() == std::vector<chunk_t>{0});
  // Exports write what they name.
  const fs::path colmap = reopened.Export(ExportFormat::kColmapText, workspace / "out" / "colmap");
  REQUIRE(ReadColmapTextModel(colmap).images.size() == damaged.reconstruction.components[0].num_images);
  REQUIRE_THROWS_WITH(reopened.Export(ExportFormat::kPly, workspace / "x.ply", 7), Catch::Contains("component 7"));
  // Damaged rasters (the last image's, at the end of chunk 0's file) are found where they are
  // read: chunk 0's cameras stay (its index is sound), its points are left out, and said so.
  const size_t points_before = damaged.reconstruction.NumPoints();
  REQUIRE(points_before > 0);
  {
    const fs::path path = reopened.workspace().PredictionPath(0);
    std::fstream file(path, std::ios::in | std::ios::out | std::ios::binary);
    file.seekp(static_cast<std::streamoff>(fs::file_size(path) - 5));
    file.put('\x5a');
  }
  Pipeline again = Pipeline::Open(workspace);
  const MergeResult& raster_damage = again.Merge();
  REQUIRE(raster_damage.rejected_predictions.size() == 1);
  REQUIRE(raster_damage.rejected_predictions[0].first == 0);
  REQUIRE_THAT(raster_damage.rejected_predictions[0].second,
               Catch::Contains("points left out") && Catch::Contains("CRC-32 mismatch"));
  REQUIRE(fs::exists(again.workspace().PredictionPath(0).string() + ".damaged"));
  REQUIRE(raster_damage.reconstruction.NumImages() == damaged.reconstruction.NumImages());
  REQUIRE(raster_damage.reconstruction.NumPoints() == 0);
  // Both chunks set aside are predicted again by the next inference and merged whole.
  {
    Pipeline repaired = Pipeline::Open(workspace);
    REQUIRE(repaired.PredictedChunks().empty());
    REQUIRE(repaired.Infer({0, 1}).inferred == 2);
    const MergeResult& whole = repaired.Merge();
    REQUIRE(whole.rejected_predictions.empty());
    REQUIRE(whole.reconstruction.NumPoints() > points_before);
  }
  REQUIRE_THROWS_WITH(Pipeline::Open(workspace / "nowhere"), Catch::Contains("not a g3ar workspace"));
  PipelineOptions unknown = SimulatedOptions();
  unknown.backbone.spec = "nerf";
  // Refused when the workspace is bound, before any stage runs, and not kept in workspace.json.
  const fs::path prepared = PreparedWorkspace("pipeline_unknown");
  const std::string settings = ReadTextFile(prepared / "workspace.json");
  REQUIRE_THROWS_WITH(Pipeline(prepared, TinyDataset(), unknown), Catch::Contains("unknown backbone 'nerf'"));
  unknown.backbone.spec = "torchscript:" + (prepared / "missing.pt").string();
  REQUIRE_THROWS_AS(Pipeline(prepared, TinyDataset(), unknown), std::invalid_argument);
  REQUIRE(ReadTextFile(prepared / "workspace.json") == settings);
}

namespace {

// Fails every prediction of the chunks it is told to (a chunk that cannot be predicted).
class FailingBackbone : public Backbone {
 public:
  FailingBackbone(std::unique_ptr<Backbone> inner, std::set<chunk_t> failing)
      : inner_(std::move(inner)), failing_(std::move(failing)) {}
  std::string Name() const override { return inner_->Name(); }
  ChunkPrediction Predict(const ImageCollection& images, const Chunk& chunk) override {
    if (failing_.count(chunk.chunk_id)) throw std::runtime_error("out of memory (test)");
    return inner_->Predict(images, chunk);
  }

 private:
  std::unique_ptr<Backbone> inner_;
  std::set<chunk_t> failing_;
};

}  // namespace

TEST_CASE("the images a failed chunk leaves behind are rescued and merged") {
  Pipeline pipeline(PreparedWorkspace("pipeline_rescue"), TinyDataset(), SimulatedOptions());
  // The chunk that fails is one inside the full plan's alignment tree (two tree edges or more),
  // so that without rescue its failure would cut the tree where the chunk graph has a way around.
  // Which chunk that is depends on the graph, whose matches differ slightly between CPUs (the
  // descriptor kernels); chunk 0 is not always one.
  const std::vector<Chunk>& planned = pipeline.Plan().chunks;
  const AlignmentForest full =
      BuildAlignmentForest(ChunkGraph(planned, pipeline.Graph().graph), AlignmentTopology::kMaximumSpanningTree);
  const auto tree_degree = [&](chunk_t k) {
    return std::count(full.parent.begin(), full.parent.end(), static_cast<int>(k)) + (full.parent[k] >= 0 ? 1 : 0);
  };
  chunk_t inner = 0;
  while (inner < planned.size() && tree_degree(inner) < 2) ++inner;
  REQUIRE(inner < planned.size());
  FailingBackbone backbone(Simulated(), {inner});
  pipeline.UseBackbones({&backbone});
  const InferenceSummary summary = pipeline.Infer();
  REQUIRE(summary.failed == std::vector<chunk_t>{inner});
  REQUIRE_FALSE(summary.rescue_chunks.empty());
  REQUIRE(summary.rescue_chunks.front() == pipeline.Plan().chunks.size());
  REQUIRE(summary.rescue_images > 0);
  const MergeResult& merge = pipeline.Merge();
  REQUIRE(merge.rescue_chunks == summary.rescue_chunks);
  REQUIRE(merge.reconstruction.NumImages() == 67);  // the failed chunk's images come from the rescue chunks
  REQUIRE(merge.reconstruction.components.size() == 1);
  const PoseEvaluation evaluation =
      EvaluatePoses(merge.reconstruction, SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 1)).GroundTruth(pipeline.Images()));
  REQUIRE(evaluation.ate_rmse < 1.0);
  // Without rescue the same failure leaves those images out.
  PipelineOptions no_rescue = SimulatedOptions();
  no_rescue.backbone.rescue = false;
  no_rescue.merge.refine.register_leftovers = false;  // the refinement would place them by PnP
  Pipeline plain(PreparedWorkspace("pipeline_no_rescue"), TinyDataset(), no_rescue);
  plain.UseBackbones({&backbone});
  REQUIRE(plain.Infer().rescue_chunks.empty());
  const MergeResult& without = plain.Merge();
  REQUIRE(without.reconstruction.NumImages() < 67);
  REQUIRE(without.missing_chunks == std::vector<chunk_t>{inner});
  // The alignment tree routes around the failed chunk: the other chunks form as many components
  // as the chunk graph without it has, although it is inside the full plan's tree.
  REQUIRE(plain.Plan().chunks.size() == planned.size());
  REQUIRE(tree_degree(inner) >= 2);
  std::vector<Chunk> others = plain.Plan().chunks;
  others.erase(others.begin() + inner);
  const AlignmentForest around = BuildAlignmentForest(ChunkGraph(others, plain.Graph().graph), AlignmentTopology::kMaximumSpanningTree);
  REQUIRE(without.reconstruction.components.size() == around.NumTrees());
}

namespace {

// Stands in for a cluster: each task runs on a worker's own Pipeline::Open of the workspace (as a
// Ray actor does) through PredictChunkTo, up to two attempts. `lie_about` reports success
// without writing; `cancel_after` reports the tasks from that one on as not started.
class WorkerExecutor : public InferenceExecutor {
 public:
  std::vector<InferenceOutcome> Predict(const std::string& workspace, const std::vector<InferenceTask>& tasks,
                                        const std::function<bool()>& cancelled) override {
    REQUIRE(static_cast<bool>(cancelled));
    if (worker == nullptr) {
      worker = std::make_unique<Pipeline>(Pipeline::Open(workspace));
      if (backbone != nullptr) worker->UseBackbones({backbone});
    }
    std::vector<InferenceOutcome> outcomes;
    for (const InferenceTask& task : tasks) {
      InferenceOutcome outcome;
      outcome.record.chunk_id = task.chunk.chunk_id;
      outcome.record.num_images = task.chunk.members.size();
      if (outcomes.size() >= cancel_after) {
        outcomes.push_back(outcome);
        continue;
      }
      ++calls[task.chunk.chunk_id];
      for (int attempt = 1; attempt <= 2 && !outcome.record.succeeded; ++attempt) {
        try {
          outcome = worker->PredictChunkTo(task.chunk, lie_about.count(task.chunk.chunk_id) ? fs::path(workspace) / "x" : task.path);
          outcome.record.device = 3;
        } catch (const std::exception& e) {
          outcome.record.error = e.what();
        }
        outcome.record.attempts = attempt;
      }
      if (lie_about.count(task.chunk.chunk_id)) fs::remove(fs::path(workspace) / "x");
      outcomes.push_back(outcome);
    }
    return outcomes;
  }
  Backbone* backbone = nullptr;  // the worker's, else the options'
  std::set<chunk_t> lie_about;
  size_t cancel_after = size_t(-1);
  std::map<chunk_t, int> calls;
  std::unique_ptr<Pipeline> worker;
};

// Reports one outcome too few.
class ShortExecutor : public InferenceExecutor {
 public:
  std::vector<InferenceOutcome> Predict(const std::string&, const std::vector<InferenceTask>& tasks,
                                        const std::function<bool()>&) override {
    return std::vector<InferenceOutcome>(tasks.size() - 1);
  }
};

}  // namespace

TEST_CASE("an inference executor predicts on workers: the local run's predictions, records and merge") {
  const PipelineOptions options = SimulatedOptions();
  Pipeline local(PreparedWorkspace("pipeline_exec_local"), TinyDataset(), options);
  local.Run();
  const size_t num_chunks = local.Plan().chunks.size();

  // Every chunk on the workers, the backbone the worker builds from the options.
  WorkerExecutor executor;
  Pipeline driver(PreparedWorkspace("pipeline_exec_remote"), TinyDataset(), options);
  driver.UseInferenceExecutor(&executor);
  const InferenceSummary summary = driver.Infer();
  REQUIRE(summary.inferred == num_chunks);
  REQUIRE(summary.failed.empty());
  REQUIRE(summary.records.size() == num_chunks);
  REQUIRE(executor.calls.size() == num_chunks);
  REQUIRE(driver.PredictedChunks().size() == num_chunks);
  for (chunk_t id = 0; id < num_chunks; ++id) {
    const auto mine = driver.workspace().ReadPredictionRecord(id);
    const auto theirs = local.workspace().ReadPredictionRecord(id);
    REQUIRE(mine.has_value());
    REQUIRE(mine->fingerprint == theirs->fingerprint);
    REQUIRE(mine->registered == theirs->registered);
    REQUIRE(mine->backbone == theirs->backbone);
    REQUIRE(mine->host == HostName());
    REQUIRE(mine->device == 3);
    REQUIRE(mine->attempts == 1);
    REQUIRE(fs::file_size(driver.workspace().PredictionPath(id)) == fs::file_size(local.workspace().PredictionPath(id)));
  }
  RequireSameReconstruction(driver.Merge().reconstruction, local.Merge().reconstruction);
  // A reopened workspace sees a finished inference.
  for (const StageRun& run : Pipeline::Open(driver.workspace().root()).Run()) REQUIRE(run.reused);

  // A chunk whose worker fails twice and one whose prediction never arrives are failed, named,
  // and left to the rescue; cancelled chunks are reported and the stage stays open.
  FailingBackbone failing(Simulated(), {1});
  WorkerExecutor faulty;
  faulty.backbone = &failing;
  faulty.lie_about = {2};
  PipelineOptions no_rescue = options;
  no_rescue.backbone.rescue = false;
  Pipeline broken(PreparedWorkspace("pipeline_exec_faulty"), TinyDataset(), no_rescue);
  broken.UseInferenceExecutor(&faulty);
  const InferenceSummary failed = broken.Infer();
  REQUIRE(failed.failed == std::vector<chunk_t>{1, 2});
  REQUIRE(failed.inferred == num_chunks - 2);
  REQUIRE(failed.missing == std::vector<chunk_t>{1, 2});
  const auto record_of = [&](chunk_t id) {
    return *std::find_if(failed.records.begin(), failed.records.end(), [&](const ChunkRunRecord& r) { return r.chunk_id == id; });
  };
  REQUIRE(record_of(1).attempts == 2);
  REQUIRE_THAT(record_of(1).error, Catch::Contains("out of memory (test)"));
  REQUIRE_THAT(record_of(2).error, Catch::Contains("no prediction at") && Catch::Contains("chunk_00002"));
  REQUIRE_FALSE(broken.workspace().ReadPredictionRecord(2).has_value());

  WorkerExecutor stopping;
  stopping.cancel_after = 1;
  Pipeline paused(PreparedWorkspace("pipeline_exec_cancel"), TinyDataset(), options);
  paused.UseInferenceExecutor(&stopping);
  const InferenceSummary cancelled = paused.Infer();
  REQUIRE(cancelled.inferred == 1);
  REQUIRE(cancelled.cancelled.size() == num_chunks - 1);
  REQUIRE(cancelled.failed.empty());
  REQUIRE_FALSE(paused.workspace().ReadRecord(Stage::kInfer).has_value());
  // The next inference predicts only the rest.
  WorkerExecutor rest;
  paused.UseInferenceExecutor(&rest);
  const InferenceSummary resumed = paused.Infer();
  REQUIRE(resumed.reused == 1);
  REQUIRE(rest.calls.size() == num_chunks - 1);
  REQUIRE(stopping.calls.count(rest.calls.begin()->first) == 0);
  RequireSameReconstruction(paused.Merge().reconstruction, local.Merge().reconstruction);

  // An executor that loses track of a chunk fails the call; a chunk naming images the workspace
  // lacks is refused by the worker's task.
  ShortExecutor short_executor;
  Pipeline confused(PreparedWorkspace("pipeline_exec_short"), TinyDataset(), options);
  confused.UseInferenceExecutor(&short_executor);
  REQUIRE_THROWS_WITH(confused.Infer(), Catch::Contains("outcomes for"));
  Chunk foreign = local.Plan().chunks[0];
  foreign.members.push_back(999);
  REQUIRE_THROWS_WITH(Pipeline::Open(local.workspace().root()).PredictChunkTo(foreign, local.workspace().root() / "y.g3p"),
                      Catch::Contains("image 999 is not in the workspace"));
  REQUIRE_FALSE(fs::exists(local.workspace().root() / "y.g3p"));
}

TEST_CASE("an image alone in its graph component is rescued into the main component") {
  // The prepared graph with every edge and pair attempt of image 5 removed: the chunker gives it a
  // chunk of its own, which the simulated backbone predicts in a frame aligned to nothing.
  const fs::path ws = PreparedWorkspace("pipeline_stranded");
  {
    GraphBuildResult graph = LoadGraphBuildResult(ws / "graph");
    GraphBuildResult cut;
    cut.graph = ProximityGraph(graph.graph.NumImages());
    for (const ProximityEdge& edge : graph.graph.edges()) {
      if (edge.image_id1 != 5 && edge.image_id2 != 5) cut.graph.AddEdge(edge);
    }
    for (const PairAttempt& attempt : graph.attempts) {
      if (attempt.image_id1 != 5 && attempt.image_id2 != 5) cut.attempts.push_back(attempt);
    }
    cut.inlier_matches = graph.inlier_matches;
    cut.stats = graph.stats;
    SaveGraphBuildResult(cut, ws / "graph");  // the stage record (fingerprint) stays: it is reused
    Workspace(ws).ForgetRecord(Stage::kChunks);
  }
  Pipeline pipeline(ws, TinyDataset(), SimulatedOptions());
  const ChunkPlan& plan = pipeline.Plan();
  const auto alone = std::find_if(plan.chunks.begin(), plan.chunks.end(),
                                  [](const Chunk& chunk) { return chunk.core_images == std::vector<image_t>{5}; });
  REQUIRE(alone != plan.chunks.end());
  const InferenceSummary summary = pipeline.Infer();
  REQUIRE(summary.rescue_images == 1);
  const MergeResult& merge = pipeline.Merge();
  REQUIRE(merge.rescue_chunks.size() == 1);
  REQUIRE(merge.reconstruction.NumImages() == 67);
  REQUIRE(merge.reconstruction.components.size() == 1);  // image 5 joined the others
  REQUIRE(merge.missing_chunks.empty());
  for (const ReconstructionComponent& component : merge.reconstruction.components) {
    REQUIRE(std::find(component.chunks.begin(), component.chunks.end(), alone->chunk_id) == component.chunks.end());
  }
  const PoseEvaluation evaluation =
      EvaluatePoses(merge.reconstruction, SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 1)).GroundTruth(pipeline.Images()));
  REQUIRE(evaluation.ate_rmse < 1.0);
  // rescue_min_component = 1: the image stays alone in a component of its own.
  PipelineOptions keep = SimulatedOptions();
  keep.backbone.rescue_min_component = 1;
  Pipeline kept(ws, TinyDataset(), keep);
  kept.Run();  // another infer fingerprint: predicted again
  REQUIRE(kept.Merge().reconstruction.components.size() == 2);
  // Its one-image chunk fails: the rescue chunk still takes the image, and the merge reports the
  // failed chunk missing.
  PipelineOptions reseeded = SimulatedOptions();
  reseeded.backbone.simulated_seed = 7;  // another infer fingerprint
  Pipeline failing(ws, TinyDataset(), reseeded);
  FailingBackbone backbone(Simulated(), {alone->chunk_id});
  failing.UseBackbones({&backbone});
  REQUIRE(failing.Infer().failed == std::vector<chunk_t>{alone->chunk_id});
  const MergeResult& rescued = failing.Merge();
  REQUIRE(rescued.rescue_chunks.size() == 1);
  REQUIRE(rescued.reconstruction.NumImages() == 67);
  REQUIRE(rescued.reconstruction.components.size() == 1);
  REQUIRE(rescued.missing_chunks == std::vector<chunk_t>{alone->chunk_id});
}

TEST_CASE("baseline chunkings (sequential, similarity order) and the pose-graph refinement on tiny") {
  const fs::path dataset = TinyDataset();
  const std::vector<RegisteredImage> truth = [&] {
    Pipeline probe(testing::FreshTempDir("pipeline_probe"), dataset, SimulatedOptions());
    return SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 1)).GroundTruth(probe.Images());
  }();

  // A window baseline as the harness runs it: windows of 26 with 10 shared, chained, no rescue.
  const auto window_baseline = [](ChunkingMethod method) {
    PipelineOptions options = SimulatedOptions();
    options.chunking.method = method;
    options.chunking.overlap = 10;
    options.merge.topology = AlignmentTopology::kChunkOrderChain;
    options.backbone.rescue = false;
    return options;
  };

  SECTION("VGGT-Long style: windows over image order, chained, no graph and no features") {
    PipelineOptions options = window_baseline(ChunkingMethod::kSequential);
    const fs::path ws = testing::FreshTempDir("pipeline_sequential");
    Pipeline pipeline(ws, dataset, options);
    pipeline.Run();
    REQUIRE(pipeline.Graph().graph.NumEdges() == 0);
    REQUIRE(pipeline.Graph().attempts.empty());
    REQUIRE((!fs::exists(ws / "features") || fs::is_empty(ws / "features")));
    const ChunkPlan& plan = pipeline.Plan();
    REQUIRE(plan.chunks.size() == 4);  // windows of 26 every 16 images over 67
    REQUIRE(plan.chunks[1].members.front() == 16);
    REQUIRE(plan.chunks[1].members.size() == 26);
    const MergeResult& merge = pipeline.Merge();
    REQUIRE(merge.alignments.size() == 3);
    for (const EdgeAlignment& alignment : merge.alignments) {
      REQUIRE(std::max(alignment.child_chunk, alignment.parent_chunk) == std::min(alignment.child_chunk, alignment.parent_chunk) + 1);
    }
    const PoseEvaluation evaluation = EvaluatePoses(merge.reconstruction, truth);
    REQUIRE(evaluation.coverage == 1.0);
    REQUIRE(evaluation.ate_rmse < 2.0);
    // The graph method's fingerprint differs: switching back rebuilds the graph.
    PipelineOptions graph_options = options;
    graph_options.chunking.method = ChunkingMethod::kGraph;
    Pipeline switched(ws, dataset, graph_options);
    REQUIRE(switched.Graph().graph.NumEdges() > 0);
  }

  SECTION("MERG3R style: windows over a similarity order of VLAD descriptors") {
    PipelineOptions options = window_baseline(ChunkingMethod::kSimilarity);
    Pipeline pipeline(testing::FreshTempDir("pipeline_similarity"), dataset, options);
    pipeline.Run();
    REQUIRE(pipeline.Graph().graph.NumEdges() == 0);
    const ChunkPlan& plan = pipeline.Plan();
    REQUIRE(plan.chunks.size() == 4);
    // The windows follow the similarity path, not image order.
    bool reordered = false;
    for (const Chunk& chunk : plan.chunks) {
      reordered |= !std::is_sorted(chunk.members.begin(), chunk.members.end());
    }
    REQUIRE(reordered);
    const PoseEvaluation evaluation = EvaluatePoses(pipeline.Merge().reconstruction, truth);
    REQUIRE(evaluation.coverage == 1.0);
    REQUIRE(evaluation.ate_rmse < 5.0);
    options.retrieval.method = RetrievalMethod::kNone;
    REQUIRE_THROWS_WITH(Pipeline(testing::FreshTempDir("pipeline_similarity_none"), dataset, options).Plan(),
                        Catch::Contains("needs a global descriptor"));
  }

  SECTION("pose-graph refinement: loop edges aligned, cost reduced, recorded in merge.json") {
    PipelineOptions options = SimulatedOptions();
    options.merge.assembler.pose_graph.enabled = true;
    const fs::path ws = PreparedWorkspace("pipeline_pose_graph");
    Pipeline pipeline(ws, dataset, options);
    pipeline.Run();
    const MergeResult& merge = pipeline.Merge();
    REQUIRE(merge.pose_graph.has_value());
    REQUIRE_FALSE(merge.loop_alignments.empty());
    REQUIRE(merge.pose_graph->edges > merge.alignments.size());
    REQUIRE(merge.pose_graph->final_cost <= merge.pose_graph->initial_cost);
    const PoseEvaluation evaluation = EvaluatePoses(merge.reconstruction, truth);
    REQUIRE(evaluation.coverage == 1.0);
    REQUIRE(evaluation.ate_rmse < 1.0);
    Pipeline reopened = Pipeline::Open(ws);
    const MergeResult& again = reopened.Merge();
    REQUIRE(again.pose_graph.has_value());
    REQUIRE(again.pose_graph->edges == merge.pose_graph->edges);
    REQUIRE(again.loop_alignments.size() == merge.loop_alignments.size());
  }
}

TEST_CASE("a reused stage whose files are damaged is computed again, and counted, not fatal") {
  const fs::path workspace = PreparedWorkspace("pipeline_damaged_stage");
  const size_t num_chunks = Pipeline::Open(workspace).Plan().chunks.size();
  const auto last_reused = [](const Pipeline& pipeline) { return pipeline.stage_runs().back().reused; };
  fs::resize_file(workspace / "chunks" / "plan.g3c", 10);  // torn
  {
    Pipeline pipeline = Pipeline::Open(workspace);
    REQUIRE(pipeline.Plan().chunks.size() == num_chunks);
    REQUIRE_FALSE(last_reused(pipeline));
    REQUIRE_THAT(pipeline.WriteSummary(), Catch::Contains("\"damaged_stages_recomputed\": 1"));
  }
  {
    std::fstream file(workspace / "graph" / "graph.g3g", std::ios::in | std::ios::out | std::ios::binary);
    file.seekp(40);
    file.put('\x5a');  // a flipped byte: the CRC-32 finds it
  }
  {
    Pipeline pipeline = Pipeline::Open(workspace);
    REQUIRE(pipeline.Graph().graph.NumEdges() > 0);
    REQUIRE_FALSE(last_reused(pipeline));
  }
  {
    Pipeline pipeline = Pipeline::Open(workspace);
    REQUIRE(pipeline.Plan().chunks.size() == num_chunks);
    REQUIRE(last_reused(pipeline));  // the plan's fingerprint is of the graph's inputs, not its bytes
    REQUIRE(pipeline.Infer().failed.empty());
    const size_t registered = pipeline.Merge().reconstruction.NumImages();
    REQUIRE(registered > 0);
    WriteTextFile(workspace / "merge" / "merge.json", "{\"num_images\": \"garbage\"}\n");
    Pipeline again = Pipeline::Open(workspace);
    REQUIRE(again.Merge().reconstruction.NumImages() == registered);
    REQUIRE_FALSE(last_reused(again));
  }
  REQUIRE(Pipeline::Open(workspace).Merge().reconstruction.NumImages() > 0);
}
