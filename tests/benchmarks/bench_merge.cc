// Merge-stage benchmark: the robust Sim(3) solve at 100k correspondences, and assembling 1,000
// chunks of 95 images (chunk graph, maximum spanning tree, composition, cameras) with the
// pairwise Sim(3) results given, i.e. excluding the solves.
//   g3ar_bench_merge [--repeats N]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "g3ar/merge/chunk_assembler.h"

using namespace g3ar;

namespace {

using Clock = std::chrono::steady_clock;

double Milliseconds(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

double Median(std::vector<double> values) {
  std::sort(values.begin(), values.end());
  return values[values.size() / 2];
}

Eigen::Quaterniond RandomRotation(std::mt19937_64& rng) {
  std::normal_distribution<double> normal(0.0, 1.0);
  return Eigen::Quaterniond(normal(rng), normal(rng), normal(rng), normal(rng)).normalized();
}

void BenchSolver(int repeats) {
  const size_t n = 100000;
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> box(-5.0, 5.0), unit(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 1.0);
  const Sim3d truth(1.7, RandomRotation(rng), Eigen::Vector3d(3, -2, 1));
  Points3d source(n, 3), target(n, 3);
  Eigen::VectorXd confidence(n);
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d x(box(rng), box(rng), box(rng));
    Eigen::Vector3d y = truth * x + 0.01 * Eigen::Vector3d(normal(rng), normal(rng), normal(rng));
    if (unit(rng) < 0.3) y += Eigen::Vector3d(normal(rng), normal(rng), normal(rng)) * 3.0;
    source.row(i) = x.transpose();
    target.row(i) = y.transpose();
    confidence[i] = 1.0 + 4.0 * unit(rng);
  }
  // VGGT-Long defaults (Huber 0.1, <= 20 iterations, tolerance 1e-9), then the worst case where
  // the tolerance never stops the loop.
  Sim3SolverOptions worst_case;
  worst_case.tolerance = 0;
  for (const auto& [label, options] : {std::make_pair("defaults", Sim3SolverOptions()),
                                       std::make_pair("tolerance 0: until the cost stops changing", worst_case)}) {
    const Sim3Solver solver(options);
    std::vector<double> times;
    Sim3Result result;
    for (int r = 0; r < repeats; ++r) {
      const auto start = Clock::now();
      result = solver.Solve(source, target, confidence);
      times.push_back(Milliseconds(start));
    }
    std::printf("sim3 solve (%s), %zu correspondences (30%% outliers), 1 thread: median %.2f ms, "
                "min %.2f ms (%d IRLS iterations, %.1f%% inliers, rotation error %.4f deg, scale "
                "error %.2e)\n",
                label, n, Median(times), *std::min_element(times.begin(), times.end()),
                result.stats.iterations, 100.0 * result.stats.inlier_fraction,
                result.target_from_source.rotation.angularDistance(truth.rotation) * 180.0 / M_PI,
                std::abs(result.target_from_source.scale / truth.scale - 1.0));
  }
}

void BenchAssembly(int repeats) {
  const int num_chunks = 1000, core = 75, borrowed = 10;  // 75 core + 2 x 10 borrowed = 95
  const size_t num_images = static_cast<size_t>(num_chunks) * core;
  std::mt19937_64 rng(2);
  std::uniform_real_distribution<double> unit(0.0, 1.0);

  // Proximity: temporal edges plus "cross-strip" edges 40 chunks apart.
  ProximityGraph graph(num_images);
  for (image_t i = 0; i + 1 < num_images; ++i) {
    graph.AddEdge({i, i + 1, EdgeKind::kTemporal, 800, 0.8, 640.0});
  }
  for (image_t i = 0; i + 40 * core < num_images; i += 7) {
    const double w = 200 + 600 * unit(rng);
    graph.AddEdge({i, static_cast<image_t>(i + 40 * core), EdgeKind::kRetrieval, 500, 0.9, w});
  }
  std::vector<Chunk> chunks(num_chunks);
  for (int k = 0; k < num_chunks; ++k) {
    Chunk& chunk = chunks[k];
    chunk.chunk_id = k;
    for (int j = 0; j < core; ++j) chunk.core_images.push_back(k * core + j);
    chunk.members = chunk.core_images;
    const int partners[2] = {k - 1, k + 40 < num_chunks ? k + 40 : k + 1};
    for (int partner : partners) {
      if (partner < 0 || partner >= num_chunks) continue;
      for (int j = 0; j < borrowed; ++j) chunk.members.push_back(partner * core + j);
    }
  }
  std::vector<Sim3d> chunk_from_world(num_chunks);
  std::vector<ChunkPrediction> predictions(num_chunks);
  for (int k = 0; k < num_chunks; ++k) {
    chunk_from_world[k] = Sim3d(0.5 + unit(rng), RandomRotation(rng), Eigen::Vector3d(unit(rng), unit(rng), unit(rng)));
    ChunkPrediction& prediction = predictions[k];
    prediction.chunk_id = k;
    prediction.width = 518;
    prediction.height = 392;
    for (image_t image : chunks[k].members) {
      ImagePrediction p;
      p.image_id = image;
      p.cam_from_chunk = chunk_from_world[k].TransformCameraPose(
          Rigid3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(image * 0.1, 0, 50)));
      p.K << 400, 0, 259, 0, 400, 196, 0, 0, 1;
      p.to_original = {7.7, 7.7, 3.35, 3.35, 4000, 3000};
      prediction.images.push_back(std::move(p));
    }
  }

  ChunkAssemblerOptions options;
  options.merge_points = false;
  const ChunkAssembler assembler(options);
  std::vector<double> graph_ms, tree_ms, compose_ms, total_ms;
  size_t images = 0, edges = 0;
  for (int r = 0; r < repeats; ++r) {
    const auto start = Clock::now();
    const ChunkGraph chunk_graph(chunks, graph);
    graph_ms.push_back(Milliseconds(start));
    const auto tree_start = Clock::now();
    const AlignmentForest forest = BuildAlignmentForest(chunk_graph, AlignmentTopology::kMaximumSpanningTree);
    tree_ms.push_back(Milliseconds(tree_start));
    // The solves' results, given (this benchmark excludes them).
    std::vector<EdgeAlignment> alignments;
    for (uint32_t chunk : forest.order) {
      if (forest.parent[chunk] < 0) continue;
      EdgeAlignment a;
      a.parent_chunk = forest.parent[chunk];
      a.child_chunk = chunk;
      a.graph_edge = forest.parent_edge[chunk];
      a.parent_from_child = chunk_from_world[forest.parent[chunk]] * chunk_from_world[chunk].Inverse();
      alignments.push_back(a);
    }
    const auto compose_start = Clock::now();
    const AssemblyResult result = assembler.Compose(chunks, chunk_graph, forest, predictions, std::move(alignments));
    compose_ms.push_back(Milliseconds(compose_start));
    total_ms.push_back(Milliseconds(start));
    images = result.reconstruction.NumImages();
    edges = chunk_graph.edges().size();
  }
  std::printf("assembly, %d chunks x 95 images (%zu images, %zu chunk-graph edges), excluding Sim3 solves: "
              "median total %.1f ms (chunk graph %.1f, spanning tree %.2f, compose + cameras %.1f)\n",
              num_chunks, images, edges, Median(total_ms), Median(graph_ms), Median(tree_ms), Median(compose_ms));
}

}  // namespace

int main(int argc, char** argv) {
  int repeats = 10;
  for (int i = 1; i + 1 < argc; ++i) {
    if (std::strcmp(argv[i], "--repeats") == 0) repeats = std::max(1, std::atoi(argv[i + 1]));
  }
  BenchSolver(repeats);
  BenchAssembly(repeats);
  return 0;
}
