// Aligns a synthetic survey's chunks with the installed g3ar and checks the result.
#include <cstdio>
#include <cstring>

#include <g3ar/core/version.h>
#include <g3ar/eval/metrics.h>
#include <g3ar/merge/chunk_assembler.h>
#include <g3ar/synth/synthetic_chunks.h>

int main() {
  g3ar::SyntheticChunksOptions scene_options;
  scene_options.seed = 7;
  const g3ar::SyntheticChunks scene = g3ar::MakeSyntheticChunks(scene_options);

  const g3ar::ChunkGraph chunk_graph(scene.chunks, scene.graph);
  const g3ar::AlignmentForest forest =
      g3ar::BuildAlignmentForest(chunk_graph, g3ar::AlignmentTopology::kMaximumSpanningTree);
  const g3ar::AssemblyResult result =
      g3ar::ChunkAssembler().Assemble(scene.chunks, chunk_graph, forest, scene.predictions);
  const g3ar::PoseEvaluation evaluation =
      g3ar::EvaluatePoses(result.reconstruction, scene.ground_truth);

  std::printf("consumer: %zu chunks, %zu images registered, ATE RMSE %.3g m\n",
              scene.chunks.size(), result.reconstruction.NumImages(), evaluation.ate_rmse);
  std::printf("consumer: g3ar %s (package %s)\n", g3ar::kVersion, G3AR_PACKAGE_VERSION);
  const bool ok = evaluation.coverage == 1.0 && evaluation.ate_rmse < 1e-6 &&
                  std::strcmp(g3ar::kVersion, G3AR_PACKAGE_VERSION) == 0;
  std::printf(ok ? "consumer: ok\n" : "consumer: FAILED\n");
  return ok ? 0 : 1;
}
