// Chunking (docs/chunking.md): each connected component of the proximity graph is cut by
// weighted METIS (low-weight cuts) into partitions P_k of at most b_p images; components within
// budget stay whole; components without usable adjacency (all weights zero, or METIS failing) are
// split sequentially in image order. Each partition then grows by its highest-proximity outside
// neighbours (max w_ij to the partition) into the chunk C_k of at most b_c images.
// Two baseline chunkings are provided for comparison (the paper's controlled comparison, same
// chunk budget): sequential windows over image order, as VGGT-Long chunks a sequence, and
// windows over a similarity order (a greedy Hamiltonian path through the images by
// global-descriptor similarity), as MERG3R orders an unordered collection.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "g3ar/chunking/chunk.h"
#include "g3ar/graph/proximity_graph.h"
#include "g3ar/retrieval/retriever.h"

namespace g3ar {

struct ChunkerOptions {
  int partition_budget = 75;  // b_p: most core images per chunk
  int chunk_budget = 95;      // b_c: most members per chunk after expansion
  int metis_seed = 0;         // METIS's random seed (deterministic partitions)
  void Check() const;
};

// How a chunk's core was formed.
enum class PartitionMethod : uint8_t {
  kWholeComponent = 0,  // the component fits the budget
  kMetis = 1,
  kSequential = 2,      // no usable adjacency
};
const char* PartitionMethodName(PartitionMethod method);

struct ChunkStats {
  uint32_t component = 0;       // proximity-graph component (index into Components())
  PartitionMethod method = PartitionMethod::kWholeComponent;  // how the core was formed
  double internal_weight = 0;   // sum of w_ij inside the core
  double cut_weight = 0;        // sum of w_ij from the core to other cores
  size_t expanded = 0;          // members added by expansion
};

struct ChunkPlan {
  std::vector<Chunk> chunks;      // ids 0..n-1 in this order
  std::vector<ChunkStats> stats;  // one per chunk
  size_t num_images = 0;          // images of the collection, each a core of one chunk

  // Throws std::invalid_argument unless every image is a core image of exactly one chunk.
  void Check() const;
  void Save(const std::filesystem::path& path) const;
  static ChunkPlan Load(const std::filesystem::path& path);
};

class Chunker {
 public:
  explicit Chunker(const ChunkerOptions& options = {});
  const ChunkerOptions& options() const { return options_; }
  ChunkPlan Plan(const ProximityGraph& graph) const;

 private:
  ChunkerOptions options_;
};

struct SequentialChunkerOptions {
  int chunk_size = 95;  // members per chunk
  int overlap = 35;     // members shared by consecutive chunks
  void Check() const;
};

// Chunks over image-id order (flights one after another, frames in order): chunk k's members
// are [k s, k s + chunk_size) with s = chunk_size - overlap, its core [k s, (k + 1) s) (the last
// chunk's core runs to the end).
ChunkPlan SequentialChunks(size_t num_images, const SequentialChunkerOptions& options = {});
// The same windows over a given order of the images (a permutation of 0..n-1).
ChunkPlan SequentialChunks(const std::vector<image_t>& order, const SequentialChunkerOptions& options = {});

// A greedy Hamiltonian path through `neighbours.size()` images by similarity: `neighbours[i]`
// holds image i's retrieved images, best first (Retriever::Retrieve; the lists are made
// symmetric). The path starts at the image whose best similarity is lowest (an end of the
// collection), steps to the most similar unvisited image of the current one, and when all of
// those are visited jumps to the unvisited image most similar to any visited one (the lowest id
// when none is linked). Ties go to the lower id, so the order is deterministic.
std::vector<image_t> SimilarityOrder(const std::vector<std::vector<ScoredImage>>& neighbours);

// How the pipeline forms chunks: G3AR's graph chunking, or one of the baselines above.
enum class ChunkingMethod : uint8_t {
  kGraph = 0,       // METIS over the verified proximity graph (Chunker)
  kSequential = 1,  // VGGT-Long style: windows over image order
  kSimilarity = 2,  // MERG3R style: windows over SimilarityOrder of global descriptors
};
const char* ChunkingMethodName(ChunkingMethod method);
ChunkingMethod ChunkingMethodFromName(const std::string& name);

}  // namespace g3ar
