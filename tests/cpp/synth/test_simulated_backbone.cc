#include <algorithm>

#include <catch2/catch.hpp>

#include "g3ar/eval/metrics.h"
#include "g3ar/merge/chunk_assembler.h"
#include "g3ar/synth/simulated_backbone.h"
#include "test_utils.h"

using namespace g3ar;
using Catch::Matchers::Contains;

namespace {

std::shared_ptr<const SyntheticSurvey> TinySurvey() {
  static const auto survey =
      std::make_shared<const SyntheticSurvey>(SyntheticSurvey::Make(SurveyOptions::Preset("tiny", 2)));
  return survey;
}

Chunk MakeChunk(chunk_t id, image_t first, int core, int members) {
  Chunk chunk;
  chunk.chunk_id = id;
  for (int k = 0; k < members; ++k) {
    chunk.members.push_back(first + k);
    if (k < core) chunk.core_images.push_back(first + k);
  }
  return chunk;
}

// Per-pixel relative depth errors of a prediction against depth rendered with the true pose and
// the prediction's own K (so a focal error does not count as depth error).
std::vector<std::pair<double, float>> DepthErrors(const SyntheticSurvey& survey, const ImageCollection& images,
                                                  const ChunkPrediction& prediction, double scale) {
  std::vector<std::pair<double, float>> errors;
  for (const ImagePrediction& image : prediction.images) {
    const size_t index = *survey.FindImage(images.Image(image.image_id).name);
    RenderOptions depth_only;
    depth_only.render_color = false;
    const Camera model = Camera::FromK(image.K, prediction.width, prediction.height);
    const RenderedView truth = RenderView(survey.scene(), model, survey.images()[index].cam_from_world, depth_only);
    for (int v = 0; v < prediction.height; v += 3) {
      for (int u = 0; u < prediction.width; u += 3) {
        if (!image.valid(v, u) || truth.depth(v, u) <= 0) continue;
        errors.emplace_back(std::abs(image.depth(v, u) / scale / truth.depth(v, u) - 1.0),
                            image.confidence_normalized(v, u));
      }
    }
  }
  return errors;
}

}  // namespace

TEST_CASE("exact simulated predictions map back to the ground truth with the chunk transform") {
  const auto survey = TinySurvey();
  const ImageCollection images = survey->Collection();
  SimulatedBackboneOptions options = SimulatedBackboneOptions::Preset("exact");
  options.colors = false;
  SimulatedBackbone backbone(survey, options);
  REQUIRE(backbone.Name() == "simulated-exact");
  const Chunk chunk = MakeChunk(4, 3, 4, 6);
  const ChunkPrediction prediction = backbone.Predict(images, chunk);
  REQUIRE(prediction.width == 518);
  REQUIRE(prediction.height == 392);
  const Sim3d chunk_from_world = backbone.ChunkFrames().at(4);
  const Sim3d world_from_chunk = chunk_from_world.Inverse();
  for (const ImagePrediction& image : prediction.images) {
    const size_t index = *survey->FindImage(images.Image(image.image_id).name);
    const Rigid3d truth = survey->images()[index].cam_from_world;
    const Rigid3d recovered = world_from_chunk.TransformCameraPose(image.cam_from_chunk);
    REQUIRE(testing::RotationErrorDeg(recovered.rotation, truth.rotation) < 1e-9);
    REQUIRE((recovered.Inverse().translation - truth.Inverse().translation).norm() < 1e-8);
  }
  const auto errors = DepthErrors(*survey, images, prediction, chunk_from_world.scale);
  REQUIRE(errors.size() > 10000);
  double worst = 0;
  for (const auto& [error, confidence] : errors) worst = std::max(worst, error);
  REQUIRE(worst < 1e-5);
  // Intrinsics map back to the original camera.
  const ImagePrediction& first = prediction.images.front();
  const Camera& camera = survey->camera();
  REQUIRE(first.K(0, 0) * first.to_original.scale_x == Approx(camera.fx));
  REQUIRE(first.K(0, 2) * first.to_original.scale_x + first.to_original.offset_x == Approx(camera.cx));
}

TEST_CASE("noisy simulated predictions stay within the configured noise, confidence tracks error") {
  const auto survey = TinySurvey();
  const ImageCollection images = survey->Collection();
  SimulatedBackboneOptions options = SimulatedBackboneOptions::Preset("pi3");
  options.colors = false;
  options.seed = 9;
  SimulatedBackbone backbone(survey, options);
  const ChunkPrediction prediction = backbone.Predict(images, MakeChunk(0, 10, 8, 10));
  const Sim3d chunk_from_world = backbone.ChunkFrames().at(0);
  auto errors = DepthErrors(*survey, images, prediction, chunk_from_world.scale);
  std::vector<double> values;
  double error_confident = 0, error_doubtful = 0;
  size_t confident = 0, doubtful = 0;
  for (const auto& [error, confidence] : errors) {
    values.push_back(error);
    if (confidence > 0.7f) {
      error_confident += error;
      ++confident;
    } else if (confidence < 0.3f) {
      error_doubtful += error;
      ++doubtful;
    }
  }
  std::nth_element(values.begin(), values.begin() + values.size() / 2, values.end());
  const double median = values[values.size() / 2];
  // Median |N(0, sigma)| = 0.674 sigma; outliers and edge bleeding add a little.
  REQUIRE(median == Approx(0.674 * options.depth_noise).epsilon(0.25));
  REQUIRE(confident > 1000);
  REQUIRE(doubtful > 100);
  REQUIRE(error_confident / confident < 0.5 * (error_doubtful / doubtful));
  // Rotation noise: every image within 4 sigma of the truth.
  const Sim3d world_from_chunk = chunk_from_world.Inverse();
  for (const ImagePrediction& image : prediction.images) {
    const size_t index = *survey->FindImage(images.Image(image.image_id).name);
    const Rigid3d recovered = world_from_chunk.TransformCameraPose(image.cam_from_chunk);
    REQUIRE(testing::RotationErrorDeg(recovered.rotation, survey->images()[index].cam_from_world.rotation) <
            4 * options.rotation_noise_deg);
  }
  REQUIRE(std::abs(prediction.images[0].K(0, 0) * prediction.images[0].to_original.scale_x /
                   survey->camera().fx - 1.0) < 4 * options.focal_error);
}

TEST_CASE("simulated chunks of a survey merge back into the true frame") {
  const auto survey = TinySurvey();
  const ImageCollection images = survey->Collection();
  SimulatedBackboneOptions options = SimulatedBackboneOptions::Preset("exact");
  options.model_width = 160;
  options.model_height = 120;
  SimulatedBackbone backbone(survey, options);
  const std::vector<Chunk> chunks = {MakeChunk(0, 0, 8, 11), MakeChunk(1, 8, 8, 11), MakeChunk(2, 16, 8, 8)};
  ProximityGraph graph(images.NumImages());
  for (image_t i = 0; i + 1 < 24; ++i) graph.AddEdge({i, i + 1, EdgeKind::kTemporal, 500, 0.8, 400.0});
  std::vector<ChunkPrediction> predictions;
  for (const Chunk& chunk : chunks) predictions.push_back(backbone.Predict(images, chunk));
  const ChunkGraph chunk_graph(chunks, graph);
  const AssemblyResult result = ChunkAssembler().Assemble(
      chunks, chunk_graph, BuildAlignmentForest(chunk_graph, AlignmentTopology::kMaximumSpanningTree),
      predictions);
  REQUIRE(result.NumFailedAlignments() == 0);
  const PoseEvaluation evaluation = EvaluatePoses(result.reconstruction, survey->GroundTruth(images));
  REQUIRE(evaluation.num_registered == 24);
  REQUIRE(evaluation.ate_rmse < 0.01);  // metres; float depth is the only error
  REQUIRE(result.reconstruction.colors.rows() > 0);
}

TEST_CASE("the simulated backbone rejects images the survey does not know") {
  const auto survey = TinySurvey();
  std::vector<ImageInfo> infos(1);
  infos[0].name = "elsewhere/1.jpg";
  infos[0].sequence_id = 0;
  const ImageCollection foreign = ImageCollection::FromImages(infos, {"elsewhere"});
  SimulatedBackbone backbone(survey, SimulatedBackboneOptions::Preset("vggt"));
  Chunk chunk;
  chunk.chunk_id = 0;
  chunk.core_images = chunk.members = {0};
  REQUIRE_THROWS_WITH(backbone.Predict(foreign, chunk), Contains("not in the survey"));
  REQUIRE_THROWS_WITH(SimulatedBackboneOptions::Preset("dust3r"), Contains("unknown simulated backbone preset"));
}
