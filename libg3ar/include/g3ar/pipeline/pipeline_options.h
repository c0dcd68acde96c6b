// The pipeline's options: one struct per stage, nested as the stages are (GLOMAP's mapper
// options, COLMAP's nested option structs), plus named presets. The whole tree serialises to
// JSON, so a workspace records exactly what produced it and a stage knows when its inputs or
// options changed (workspace.h).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "g3ar/backbone/backbone_registry.h"
#include "g3ar/chunking/chunker.h"
#include "g3ar/core/image_collection.h"
#include "g3ar/features/matcher_registry.h"
#include "g3ar/features/sift_matcher.h"
#include "g3ar/graph/graph_builder.h"
#include "g3ar/merge/streaming_merge.h"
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
  RetrievalMethod method = RetrievalMethod::kVlad;  // vlad | gps | none: what proposes pairs
  VladOptions vlad;         // method vlad: the vocabulary and descriptors
  GpsRetrieverOptions gps;  // method gps: the distance limit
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
  int overlap = 35;                // baselines: images shared by consecutive windows
  int similarity_neighbours = 30;  // similarity: retrieved images per image for the path
  void Check() const;
};

struct PipelineOptions {
  std::string preset = "paper";  // the preset these options started from (informative)
  ImageCollectionOptions images;    // reading the images: files, manifest, EXIF/XMP
  MatcherStageOptions matcher;      // which local features match the pairs (sift, or a learned one)
  SiftMatcherOptions features;      // SIFT extraction and matching (matcher sift)
  RetrievalStageOptions retrieval;  // the global descriptor that proposes retrieval pairs
  GraphBuilderOptions graph;        // candidate pairs and their verification
  ChunkingStageOptions chunking;    // the graph chunker's budgets, or a baseline
  BackboneStageOptions backbone;    // which backbone predicts the chunks, on what
  MergeStageOptions merge;          // chunk alignment, merged points, georeferencing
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
