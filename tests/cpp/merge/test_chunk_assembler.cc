#include <random>
#include <set>

#include <catch2/catch.hpp>

#include "g3ar/eval/metrics.h"
#include "g3ar/merge/chunk_assembler.h"
#include "g3ar/synth/synthetic_chunks.h"
#include "test_utils.h"

using namespace g3ar;

namespace {

// A random tree of chunks: chunk k owns 4 images and borrows 3 of its parent's; every camera
// sees 200 landmarks, so each tree edge has 600 exact keypoint correspondences.
struct RandomTree {
  std::vector<Chunk> chunks;
  ProximityGraph graph;
  std::vector<ChunkPrediction> predictions;
  std::vector<Sim3d> chunk_from_world;
  std::vector<Rigid3d> cam_from_world;
  std::vector<int> parent;
};

RandomTree MakeRandomTree(int num_chunks, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> box(-5.0, 5.0);
  RandomTree tree;
  const int per_chunk = 4;
  const size_t num_images = static_cast<size_t>(num_chunks) * per_chunk;
  tree.graph = ProximityGraph(num_images);
  Points3d landmarks(200, 3);
  for (Eigen::Index k = 0; k < landmarks.rows(); ++k) landmarks.row(k) << box(rng), box(rng), 0.4 * box(rng);
  for (size_t i = 0; i < num_images; ++i) {
    // Drawn in GCC's order of the arguments (testing::Draw3).
    const Eigen::Vector2d axis = testing::Draw2(box, rng);
    const double angle = 0.2 * box(rng) / 5.0;
    const Eigen::Quaterniond tilt(Eigen::AngleAxisd(angle, Eigen::Vector3d(axis.x(), axis.y(), 0).normalized()));
    const Eigen::Vector2d xy = testing::Draw2(box, rng);
    const Eigen::Vector3d center(xy.x(), xy.y(), -20.0);
    tree.cam_from_world.push_back(Rigid3d(tilt, center).Inverse());
  }
  for (int k = 0; k < num_chunks; ++k) {
    Chunk chunk;
    chunk.chunk_id = static_cast<chunk_t>(100 + k);  // ids need not be indices
    for (int j = 0; j < per_chunk; ++j) chunk.core_images.push_back(k * per_chunk + j);
    chunk.members = chunk.core_images;
    const int parent = k == 0 ? -1 : std::uniform_int_distribution<int>(0, k - 1)(rng);
    tree.parent.push_back(parent);
    if (parent >= 0) {
      for (int j = 0; j < 3; ++j) chunk.members.push_back(parent * per_chunk + j);
      tree.graph.AddEdge({static_cast<image_t>(k * per_chunk), static_cast<image_t>(parent * per_chunk + 3),
                          EdgeKind::kRetrieval, 1000, 1.0, 1000.0});
    }
    tree.chunks.push_back(chunk);
    tree.chunk_from_world.push_back(testing::RandomSim3(rng, 1.5, 30.0));
  }
  for (int k = 0; k < num_chunks; ++k) {
    ChunkPrediction prediction;
    prediction.chunk_id = tree.chunks[k].chunk_id;
    prediction.backbone = "exact";
    prediction.width = 640;
    prediction.height = 480;
    const Sim3d& chunk_from_world = tree.chunk_from_world[k];
    for (image_t image_id : tree.chunks[k].members) {
      ImagePrediction image;
      image.image_id = image_id;
      image.cam_from_chunk = chunk_from_world.TransformCameraPose(tree.cam_from_world[image_id]);
      image.K << 500, 0, 320, 0, 500, 240, 0, 0, 1;
      for (Eigen::Index l = 0; l < landmarks.rows(); ++l) {
        const Eigen::Vector3d in_cam = tree.cam_from_world[image_id] * Eigen::Vector3d(landmarks.row(l).transpose());
        KeypointSample sample;
        sample.keypoint_id = static_cast<uint32_t>(l);
        sample.u = 500 * in_cam.x() / in_cam.z() + 320;
        sample.v = 500 * in_cam.y() / in_cam.z() + 240;
        sample.depth = chunk_from_world.scale * in_cam.z();
        sample.confidence = 1.0f;
        image.keypoints.push_back(sample);
      }
      prediction.images.push_back(image);
    }
    tree.predictions.push_back(prediction);
  }
  return tree;
}

double MatrixError(const Sim3d& a, const Sim3d& b) {
  return (a.ToMatrix() - b.ToMatrix()).cwiseAbs().maxCoeff() / std::max(1.0, b.ToMatrix().cwiseAbs().maxCoeff());
}

}  // namespace

TEST_CASE("assembler recovers every chunk transform of a 50-chunk random tree to 1e-9") {
  const RandomTree tree = MakeRandomTree(50, 7);
  const ChunkGraph graph(tree.chunks, tree.graph);
  const AlignmentForest forest = BuildAlignmentForest(graph, AlignmentTopology::kMaximumSpanningTree);
  REQUIRE(forest.NumTrees() == 1);
  // The maximum spanning tree is the generating tree: siblings share images but no proximity.
  for (int k = 1; k < 50; ++k) {
    const int p = tree.parent[k];
    REQUIRE((forest.parent[k] == p || forest.parent[p] == k));
  }
  const AssemblyResult result = ChunkAssembler().Assemble(tree.chunks, graph, forest, tree.predictions);
  REQUIRE(result.NumFailedAlignments() == 0);
  REQUIRE(result.alignments.size() == 49);
  REQUIRE(result.reconstruction.components.size() == 1);
  const uint32_t root = forest.roots[0];
  REQUIRE(result.reconstruction.components[0].reference_chunk == tree.chunks[root].chunk_id);
  for (int k = 0; k < 50; ++k) {
    // World = the reference chunk's frame: world_from_chunk_k = root_from_world * world_from_k.
    const Sim3d expected = tree.chunk_from_world[root] * tree.chunk_from_world[k].Inverse();
    REQUIRE(result.world_from_chunk[k].has_value());
    CAPTURE(k);
    REQUIRE(MatrixError(*result.world_from_chunk[k], expected) < 1e-9);
  }
  REQUIRE(result.reconstruction.NumImages() == 200);
  for (const RegisteredImage& image : result.reconstruction.images) {
    const Rigid3d expected = tree.chunk_from_world[root].TransformCameraPose(tree.cam_from_world[image.image_id]);
    REQUIRE(testing::RotationErrorDeg(image.cam_from_world.rotation, expected.rotation) < 1e-7);
    REQUIRE((image.ProjectionCenter() - expected.Inverse().translation).norm() < 1e-7);
    // The camera comes from the chunk where the image is a core member.
    REQUIRE(image.source_chunk == 100 + image.image_id / 4);
  }
  REQUIRE(result.images_from_fallback_chunk == 0);
  // Sparse samples: each chunk's 4 core images see the same 200 landmarks, which enter the cloud
  // once per chunk (not once per view).
  REQUIRE(result.reconstruction.NumPoints() == 50 * 200);
}

TEST_CASE("a missing prediction is reported and splits the tree, nothing else is lost") {
  const RandomTree tree = MakeRandomTree(12, 8);
  const ChunkGraph graph(tree.chunks, tree.graph);
  const AlignmentForest forest = BuildAlignmentForest(graph, AlignmentTopology::kMaximumSpanningTree);
  // Drop the prediction of the reference chunk: each of its children roots a component.
  const uint32_t root = forest.roots[0];
  std::vector<ChunkPrediction> predictions;
  for (const ChunkPrediction& p : tree.predictions) {
    if (p.chunk_id != tree.chunks[root].chunk_id) predictions.push_back(p);
  }
  const AssemblyResult result = ChunkAssembler().Assemble(tree.chunks, graph, forest, predictions);
  REQUIRE(result.missing_chunks == std::vector<chunk_t>{tree.chunks[root].chunk_id});
  size_t children = 0;
  for (int k = 0; k < 12; ++k) children += forest.parent[k] == static_cast<int>(root) ? 1 : 0;
  REQUIRE(result.reconstruction.components.size() == children);
  REQUIRE(result.NumFailedAlignments() == children);
  for (const EdgeAlignment& a : result.alignments) {
    if (!a.ok()) REQUIRE(a.status == AlignmentStatus::kMissingPrediction);
  }
  // The root's 4 core images: 3 are borrowed by a child and placed from there; 1 is unplaced.
  std::set<image_t> placed;
  for (const RegisteredImage& image : result.reconstruction.images) placed.insert(image.image_id);
  REQUIRE(placed.size() + result.unplaced_images.size() == 48);
  for (image_t image : result.unplaced_images) REQUIRE(image / 4 == root);
  REQUIRE(result.images_from_fallback_chunk >= 1);
  // Within each component the geometry is still exact.
  for (int k = 0; k < 12; ++k) {
    if (k == static_cast<int>(root)) {
      REQUIRE_FALSE(result.world_from_chunk[k].has_value());
      continue;
    }
    const int component = result.chunk_component[k];
    const chunk_t reference = result.reconstruction.components[component].reference_chunk;
    const int ref = static_cast<int>(reference - 100);
    const Sim3d expected = tree.chunk_from_world[ref] * tree.chunk_from_world[k].Inverse();
    REQUIRE(MatrixError(*result.world_from_chunk[k], expected) < 1e-9);
  }
}

TEST_CASE("an edge too weak to align cuts off its subtree as a separate component") {
  RandomTree tree = MakeRandomTree(6, 9);
  const ChunkGraph graph(tree.chunks, tree.graph);
  const AlignmentForest forest = BuildAlignmentForest(graph, AlignmentTopology::kMaximumSpanningTree);
  // Pick a non-root chunk and unregister the borrowed images in its prediction.
  int weak = -1;
  for (int k = 0; k < 6 && weak < 0; ++k) {
    if (forest.parent[k] >= 0) weak = k;
  }
  const ChunkGraphEdge& edge = graph.edges()[forest.parent_edge[weak]];
  for (ImagePrediction& image : tree.predictions[weak].images) {
    if (std::find(edge.shared_images.begin(), edge.shared_images.end(), image.image_id) !=
        edge.shared_images.end()) {
      image.registered = false;
    }
  }
  const AssemblyResult result = ChunkAssembler().Assemble(tree.chunks, graph, forest, tree.predictions);
  REQUIRE(result.NumFailedAlignments() == 1);
  const auto failed = std::find_if(result.alignments.begin(), result.alignments.end(),
                                   [](const EdgeAlignment& a) { return !a.ok(); });
  REQUIRE(failed->status == AlignmentStatus::kTooFewPoints);
  REQUIRE(failed->child_chunk == tree.chunks[weak].chunk_id);
  REQUIRE(failed->message.find("0 correspondences") != std::string::npos);
  REQUIRE(result.reconstruction.components.size() == 2);
  REQUIRE(result.reconstruction.components[1].reference_chunk == tree.chunks[weak].chunk_id);
  REQUIRE(result.unplaced_images.empty());
  REQUIRE(result.reconstruction.NumImages() == 24);
}

TEST_CASE("a failed tree edge is replaced by the failed chunk's next best chunk-graph edge") {
  const RandomTree tree = MakeRandomTree(12, 8);
  const ChunkGraph graph(tree.chunks, tree.graph);
  const AlignmentForest forest = BuildAlignmentForest(graph, AlignmentTopology::kMaximumSpanningTree);
  const auto in_subtree = [&](int chunk, int root) {
    for (int k = chunk; k >= 0; k = forest.parent[k]) {
      if (k == root) return true;
    }
    return false;
  };
  // A chunk with another edge to a chunk outside its subtree (siblings share their parent's
  // images); its tree alignment is made to fail.
  int weak = -1;
  uint32_t expected_edge = 0;
  for (int k = 0; k < 12 && weak < 0; ++k) {
    if (forest.parent[k] < 0) continue;
    double best = -1;
    for (uint32_t e : graph.IncidentEdges(k)) {
      const ChunkGraphEdge& edge = graph.edges()[e];
      const int other = static_cast<int>(edge.chunk_index1) == k ? edge.chunk_index2 : edge.chunk_index1;
      if (static_cast<int>(e) == forest.parent_edge[k] || in_subtree(other, k) || edge.eta <= best) continue;
      best = edge.eta;
      expected_edge = e;
      weak = k;
    }
  }
  REQUIRE(weak >= 0);
  const ChunkAssembler assembler;
  std::vector<EdgeAlignment> alignments = assembler.AlignEdges(graph, forest, tree.predictions);
  const auto failed = std::find_if(alignments.begin(), alignments.end(),
                                   [&](const EdgeAlignment& a) { return a.graph_edge == forest.parent_edge[weak]; });
  REQUIRE(failed != alignments.end());
  failed->status = AlignmentStatus::kTooFewPoints;
  failed->message = "made to fail";
  std::vector<ChunkPair> tried;
  const auto align = [&](const ChunkPair& pair) {
    tried.push_back(pair);
    return assembler.AlignPair(tree.predictions[pair.child_index], tree.predictions[pair.parent_index],
                               graph.edges()[pair.graph_edge].shared_images);
  };

  // Without alternatives the chunk's subtree is a component of its own.
  ChunkAssemblerOptions none;
  none.max_alternative_edges = 0;
  AlignmentForest unchanged = forest;
  std::vector<EdgeAlignment> kept = alignments;
  REQUIRE(ChunkAssembler(none).ReattachFailedEdges(graph, &unchanged, &kept, align) == 0);
  REQUIRE(tried.empty());
  REQUIRE(assembler.Compose(tree.chunks, graph, unchanged, tree.predictions, kept).reconstruction.components.size() == 2);

  AlignmentForest reattached = forest;
  REQUIRE(assembler.ReattachFailedEdges(graph, &reattached, &alignments, align) == 1);
  REQUIRE(tried.size() == 1);  // the best alternative aligned at once
  CHECK(tried[0].child_index == static_cast<uint32_t>(weak));
  CHECK(tried[0].graph_edge == expected_edge);
  CHECK(reattached.parent_edge[weak] == static_cast<int>(expected_edge));
  CHECK(reattached.parent[weak] == static_cast<int>(tried[0].parent_index));
  // Parents before children, depths from the roots.
  std::vector<int> position(12, -1);
  for (size_t i = 0; i < reattached.order.size(); ++i) position[reattached.order[i]] = static_cast<int>(i);
  REQUIRE(reattached.order.size() == 12);
  for (int k = 0; k < 12; ++k) {
    REQUIRE(position[k] >= 0);
    if (reattached.parent[k] < 0) continue;
    CHECK(position[reattached.parent[k]] < position[k]);
    CHECK(reattached.depth[k] == reattached.depth[reattached.parent[k]] + 1);
  }
  const AssemblyResult result = assembler.Compose(tree.chunks, graph, reattached, tree.predictions, alignments);
  REQUIRE(result.reconstruction.components.size() == 1);
  REQUIRE(result.NumFailedAlignments() == 0);
  const int ref = static_cast<int>(result.reconstruction.components[0].reference_chunk - 100);
  for (int k = 0; k < 12; ++k) {
    const Sim3d expected = tree.chunk_from_world[ref] * tree.chunk_from_world[k].Inverse();
    REQUIRE(MatrixError(*result.world_from_chunk[k], expected) < 1e-9);
  }
  ChunkAssemblerOptions bad;
  bad.max_alternative_edges = -1;
  REQUIRE_THROWS_WITH(bad.Check(), Catch::Contains("max_alternative_edges"));
}

TEST_CASE("dense noisy chunks of a synthetic survey merge into one consistent frame") {
  SyntheticChunksOptions options;
  options.dense = true;
  options.seed = 3;
  options.rotation_noise_deg = 0.05;
  options.translation_noise = 0.05;
  options.depth_noise = 0.005;
  options.depth_outlier_fraction = 0.05;
  const SyntheticChunks scene = MakeSyntheticChunks(options);
  const ChunkGraph graph(scene.chunks, scene.graph);
  const AlignmentForest forest = BuildAlignmentForest(graph, AlignmentTopology::kMaximumSpanningTree);
  ChunkAssemblerOptions assembler_options;
  assembler_options.sim3.delta = 0.5;  // chunk frames here have scales in [1/4, 4]
  const AssemblyResult result =
      ChunkAssembler(assembler_options).Assemble(scene.chunks, graph, forest, scene.predictions);
  REQUIRE(result.NumFailedAlignments() == 0);
  const PoseEvaluation evaluation = EvaluatePoses(result.reconstruction, scene.ground_truth);
  REQUIRE(evaluation.coverage == 1.0);
  REQUIRE(evaluation.num_components == 1);
  REQUIRE(evaluation.ate_rmse < 0.5);  // metres, over a ~200 m survey at 80 m altitude
  REQUIRE(evaluation.rotation_error_max_deg < 0.5);
  // Intrinsics come back at original resolution.
  const RegisteredImage& image = result.reconstruction.images.front();
  REQUIRE(image.camera.width == 1600);
  REQUIRE(image.camera.fx == Approx(scene.ground_truth[0].camera.fx).epsilon(1e-12));
  REQUIRE(image.camera.cx == Approx(scene.ground_truth[0].camera.cx).epsilon(1e-12));
  // Merged points, brought into the true frame, lie on the terrain.
  const Reconstruction& reconstruction = result.reconstruction;
  REQUIRE(reconstruction.NumPoints() > 10000);
  const Sim3d truth_from_estimate = evaluation.component_alignments.at(0).second;
  std::vector<double> height_errors;
  for (Eigen::Index i = 0; i < reconstruction.points.rows(); ++i) {
    const Eigen::Vector3d p = truth_from_estimate * reconstruction.points.row(i).cast<double>().transpose();
    height_errors.push_back(std::abs(p.z() - SyntheticTerrainHeight(p.x(), p.y(), options.terrain_amplitude)));
  }
  std::nth_element(height_errors.begin(), height_errors.begin() + height_errors.size() / 2, height_errors.end());
  REQUIRE(height_errors[height_errors.size() / 2] < 0.5);
  REQUIRE(result.reconstruction.colors.rows() == static_cast<Eigen::Index>(result.reconstruction.NumPoints()));
}

TEST_CASE("a prediction that breaks the contract is set aside and reported, not merged") {
  RandomTree tree = MakeRandomTree(5, 10);
  const ChunkGraph graph(tree.chunks, tree.graph);
  const AlignmentForest forest = BuildAlignmentForest(graph, AlignmentTopology::kMaximumSpanningTree);
  tree.predictions[2].images[1].cam_from_chunk.translation.x() = NAN;
  const AssemblyResult result = ChunkAssembler().Assemble(tree.chunks, graph, forest, tree.predictions);
  REQUIRE(result.rejected_predictions.size() == 1);
  REQUIRE(result.rejected_predictions[0].first == tree.chunks[2].chunk_id);
  REQUIRE(result.rejected_predictions[0].second.find("not a finite rigid pose") != std::string::npos);
  REQUIRE(result.missing_chunks == std::vector<chunk_t>{tree.chunks[2].chunk_id});
  for (const RegisteredImage& image : result.reconstruction.images) {
    REQUIRE(image.cam_from_world.translation.allFinite());
    REQUIRE(image.source_chunk != tree.chunks[2].chunk_id);
  }
}
