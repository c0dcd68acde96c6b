// The merge stage end to end on a generated survey: chunks predicted in random Sim(3) frames with
// neural-like noise are aligned along the maximum spanning tree of the chunk graph and evaluated
// against the ground truth, next to the two ablation topologies on the same chunks.
//   g3ar_merge_demo [--seed N] [--sparse] [--flights N] [--out DIR]
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <string>

#include "g3ar/core/logging.h"
#include "g3ar/eval/metrics.h"
#include "g3ar/merge/chunk_assembler.h"
#include "g3ar/synth/synthetic_chunks.h"

using namespace g3ar;

namespace {

struct Arguments {
  uint64_t seed = 1;
  bool dense = true;
  int flights = 3;
  std::filesystem::path out = "build/demo";
};

Arguments Parse(int argc, char** argv) {
  Arguments args;
  for (int i = 1; i < argc; ++i) {
    const std::string flag = argv[i];
    const auto value = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "g3ar_merge_demo: %s needs a value\n", flag.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (flag == "--seed") {
      args.seed = std::stoull(value());
    } else if (flag == "--sparse") {
      args.dense = false;
    } else if (flag == "--flights") {
      args.flights = std::stoi(value());
    } else if (flag == "--out") {
      args.out = value();
    } else {
      std::fprintf(stderr, "usage: g3ar_merge_demo [--seed N] [--sparse] [--flights N] [--out DIR]\n");
      std::exit(flag == "--help" || flag == "-h" ? 0 : 2);
    }
  }
  return args;
}

}  // namespace

int main(int argc, char** argv) {
  const Arguments args = Parse(argc, argv);
  try {
    SyntheticChunksOptions scene_options;
    scene_options.seed = args.seed;
    scene_options.dense = args.dense;
    scene_options.num_flights = args.flights;
    scene_options.strips_per_flight = 5;
    scene_options.images_per_strip = 20;
    scene_options.chunk_core_size = 30;
    scene_options.chunk_max_size = 38;
    scene_options.rotation_noise_deg = 0.1;
    scene_options.translation_noise = 0.1;
    scene_options.depth_noise = 0.01;
    scene_options.depth_outlier_fraction = 0.05;
    const auto start = std::chrono::steady_clock::now();
    const SyntheticChunks scene = MakeSyntheticChunks(scene_options);
    std::printf("survey: %d flights, %zu images, %zu chunks (%s predictions in random Sim(3) frames)\n",
                args.flights, scene.ground_truth.size(), scene.chunks.size(),
                args.dense ? "dense 64x48" : "sparse keypoint");

    const ChunkGraph graph(scene.chunks, scene.graph);
    ChunkAssemblerOptions options;
    options.sim3.delta = 0.5;  // chunk frames have scales in [1/4, 4]
    const ChunkAssembler assembler(options);
    std::printf("chunk graph: %zu edges\n\n", graph.edges().size());
    std::printf("%-16s %10s %10s %10s %9s %11s %9s\n", "topology", "ATE rmse", "ATE mean", "ATE med",
                "rot max", "components", "coverage");
    std::filesystem::create_directories(args.out);
    for (AlignmentTopology topology :
         {AlignmentTopology::kMaximumSpanningTree, AlignmentTopology::kTemporalChain,
          AlignmentTopology::kSimilarityPath}) {
      const AlignmentForest forest = BuildAlignmentForest(graph, topology);
      const AssemblyResult result = assembler.Assemble(scene.chunks, graph, forest, scene.predictions);
      const PoseEvaluation evaluation = EvaluatePoses(result.reconstruction, scene.ground_truth);
      std::printf("%-16s %9.3fm %9.3fm %9.3fm %8.3fd %11zu %8.1f%%\n", AlignmentTopologyName(topology),
                  evaluation.ate_rmse, evaluation.ate_mean, evaluation.ate_median,
                  evaluation.rotation_error_max_deg, result.reconstruction.components.size(),
                  100.0 * evaluation.coverage);
      WriteEvaluationJson(args.out / (std::string("eval_") + AlignmentTopologyName(topology) + ".json"),
                          evaluation);
    }
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    std::printf("\nmetrics written to %s/eval_*.json (%.2f s)\n", args.out.c_str(), seconds);
  } catch (const std::exception& error) {
    std::fprintf(stderr, "g3ar_merge_demo: error: %s\n", error.what());
    return 1;
  }
  return 0;
}
