// The pipeline's options: one struct per stage, nested as the stages are (GLOMAP's mapper
// options, COLMAP's nested option structs), plus named presets. The whole tree serialises to
// JSON, so a workspace records exactly what produced it and a stage knows when its inputs or
// options changed (workspace.h).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "g3ar/backbone/chunk_scheduler.h"
#include "g3ar/backbone/classical_backbone.h"
#include "g3ar/chunking/chunker.h"
#include "g3ar/core/image_collection.h"
#include "g3ar/features/matcher.h"
#include "g3ar/graph/graph_builder.h"
#include "g3ar/io/georeference.h"
#include "g3ar/merge/chunk_assembler.h"
#include "g3ar/merge/chunk_graph.h"
#include "g3ar/retrieval/retriever.h"

namespace g3ar {

enum class RetrievalMethod {
  kVlad,  // VLAD of the images' own SIFT descriptors (needs no weights)
  kGps,   // nearest neighbours by GPS position (every image needs GPS)
  kNone,  // temporal candidates only
};
const char* RetrievalMethodName(RetrievalMethod method);
RetrievalMethod RetrievalMethodFromName(const std::string& name);

struct RetrievalStageOptions {
  RetrievalMethod method = RetrievalMethod::kVlad;
  VladOptions vlad;
  GpsRetrieverOptions gps;
  void Check() const;
};

// The chunk stage: G3AR's graph chunker (ChunkerOptions: b_p, b_c), or a baseline of the paper's
// controlled comparison with the same chunk budget: `sequential` (VGGT-Long: windows of
// chunk_budget images over image order, `overlap` shared) or `similarity` (MERG3R: the same
// windows over a greedy Hamiltonian path by global-descriptor similarity; the descriptor is
// retrieval.method's, its `similarity_neighbours` nearest per image). The baselines need no
// proximity graph: the graph stage then extracts and verifies nothing.
struct ChunkingStageOptions : ChunkerOptions {
  ChunkingMethod method = ChunkingMethod::kGraph;
  int overlap = 35;
  int similarity_neighbours = 30;
  void Check() const;
};

struct BackboneStageOptions {
  // Which backbone predicts the chunks:
  //   classical                chunk-local incremental SfM on the CPU (no weights)
  //   simulated[:FAMILY]       a synthetic dataset's simulator (FAMILY: vggt | pi3 | da3 | exact;
  //                            default pi3); needs DATASET/gt/survey.json from `g3ar synth`
  //   torchscript:FILE         an exported TorchScript model (a build with libtorch)
  //   python:MODULE.CLASS      a Python class (`python -m g3ar` and g3ar.Pipeline only)
  std::string spec = "classical";
  // Chunks predicted at once: classical, one per worker thread (-1: one per core); others, one
  // backbone instance per worker (devices).
  int num_workers = -1;
  std::string device = "cpu";  // torchscript: cpu | cuda | cuda:N
  ClassicalBackboneOptions classical;
  ChunkSchedulerOptions scheduler;
  uint64_t simulated_seed = 0;  // noise seed of the simulated backbone
  // Rescue: once every planned chunk is predicted, the images no prediction registered (their
  // chunk failed, or the backbone left them out) are predicted again in rescue chunks, each with
  // up to rescue_anchors registered neighbours per image (graph edges, then sub-threshold pairs,
  // then GPS), so the merge can align them (pipeline.h, PlanRescueChunks). Images of a proximity
  // graph component smaller than rescue_min_component count as lost too (while a larger
  // component exists): their own chunk would place them in a frame of their own, aligned to
  // nothing. 1 turns that off. Each rescue chunk also takes up to rescue_context registered graph
  // neighbours of its anchors (strongest edges first): chunk-local structure from motion needs a
  // pair with parallax to start from, which three anchors around a lost image seldom give, and
  // the alignment gains shared images.
  bool rescue = true;
  int rescue_anchors = 3;
  int rescue_min_component = 2;
  int rescue_context = 8;
  // The spec's kind: the text before the first ':' ("classical", "simulated", ...).
  std::string Kind() const;
  // The text after the first ':' (empty when none).
  std::string Argument() const;
  void Check() const;
};

struct MergeStageOptions {
  AlignmentTopology topology = AlignmentTopology::kMaximumSpanningTree;
  ChunkAssemblerOptions assembler;
  // The point stride is raised until the merged cloud holds at most this many points (dense
  // backbones on thousands of images would otherwise give billions).
  size_t max_points = 20000000;
  // Place each component in a local ENU frame in metres when its images carry GPS.
  bool georeference = true;
  GeoreferenceOptions georeference_options;
  void Check() const;
};

struct PipelineOptions {
  std::string preset = "paper";  // the preset these options started from (informative)
  ImageCollectionOptions images;
  SiftMatcherOptions features;
  RetrievalStageOptions retrieval;
  GraphBuilderOptions graph;
  ChunkingStageOptions chunking;
  BackboneStageOptions backbone;
  MergeStageOptions merge;
  int num_threads = -1;  // CPU threads of the feature, graph and merge stages (-1: all cores)

  // fast: smaller images and fewer features, a narrower retrieval, shorter bundle adjustment;
  // paper: the paper's settings (k=50, keep=5, ratio=3; b_p=75, b_c=95; Huber 0.1);
  // wide-retrieval: the paper's wide candidate budget (k=300, keep=40, ratio=10).
  static PipelineOptions Preset(const std::string& name);
  static std::vector<std::string> PresetNames();
  void Check() const;

  // Every field, as JSON; FromJson takes the fields it does not find from `base` (by default
  // the defaults, which are the paper preset).
  std::string ToJson(int indent = 2) const;
  static PipelineOptions FromJson(const std::string& json);
  static PipelineOptions FromJson(const std::string& json, const PipelineOptions& base);
};

}  // namespace g3ar
