// The chunk graph G_C (docs/merge.md): chunks k and l are adjacent when their expanded
// member sets share images O_kl; eta_kl = |O_kl| * max w_ij over proximity edges between the core
// partitions P_k and P_l (0 when none). Alignment topologies pick which adjacent pairs get a
// Sim(3): G3AR's maximum spanning tree, and the two ablations of the paper (temporal chain,
// similarity Hamiltonian path) on the same chunks, and the chain along the plan's chunk order that
// sequence-window baselines use.
#pragma once

#include <string>
#include <vector>

#include "g3ar/chunking/chunk.h"
#include "g3ar/graph/proximity_graph.h"

namespace g3ar {

struct ChunkGraphEdge {
  uint32_t chunk_index1 = 0;  // indices into the chunk list; chunk_index1 < chunk_index2
  uint32_t chunk_index2 = 0;  // the other chunk's index
  std::vector<image_t> shared_images;  // O_kl, ascending
  double max_cross_weight = 0;         // max w_ij, i in P_k, j in P_l
  double eta = 0;                      // |O_kl| * max_cross_weight
};

class ChunkGraph {
 public:
  // `chunks` are checked (CheckChunks); every image id must be < graph.NumImages().
  ChunkGraph(const std::vector<Chunk>& chunks, const ProximityGraph& graph);

  size_t NumChunks() const { return chunk_ids_.size(); }
  const std::vector<chunk_t>& chunk_ids() const { return chunk_ids_; }
  const std::vector<ChunkGraphEdge>& edges() const { return edges_; }
  // Edge indices at a chunk index.
  const std::vector<uint32_t>& IncidentEdges(uint32_t chunk_index) const {
    return adjacency_[chunk_index];
  }
  // Index of the edge between two chunk indices, or -1.
  int FindEdge(uint32_t chunk_index1, uint32_t chunk_index2) const;
  // Mean image id of each chunk's core partition (image ids follow flight and frame order).
  const std::vector<double>& temporal_positions() const { return temporal_positions_; }

 private:
  std::vector<chunk_t> chunk_ids_;
  std::vector<ChunkGraphEdge> edges_;
  std::vector<std::vector<uint32_t>> adjacency_;
  std::vector<double> temporal_positions_;
};

enum class AlignmentTopology {
  kMaximumSpanningTree,  // G3AR: maximum spanning tree of eta, per component
  kTemporalChain,        // VGGT-Long style: each chunk aligned to its temporal predecessor
  kSimilarityPath,       // MERG3R style: greedy Hamiltonian path by eta
  // Each chunk aligned to the latest earlier chunk of the plan it overlaps: the chain of windows
  // over a sequence (sequential chunks over image order, or over a similarity order).
  kChunkOrderChain,
};
const char* AlignmentTopologyName(AlignmentTopology topology);
AlignmentTopology AlignmentTopologyFromName(const std::string& name);

// A rooted spanning forest of the chunk graph: which Sim(3) alignments to estimate and in which
// order to compose them. Every chunk is in exactly one tree; each tree's root (its reference
// chunk) minimises the deepest root-to-leaf path.
struct AlignmentForest {
  std::vector<int> parent;         // chunk index of the parent, -1 for a root
  std::vector<int> parent_edge;    // ChunkGraph edge index to the parent, -1 for a root
  std::vector<int> depth;          // edges from the root
  std::vector<uint32_t> component;  // tree index of each chunk
  std::vector<uint32_t> roots;      // reference chunk index of each tree
  std::vector<uint32_t> order;      // chunk indices, parents before children (BFS per tree)

  size_t NumTrees() const { return roots.size(); }
  int MaxDepth() const;
  // ChunkGraph edge indices used by the forest, in `order`.
  std::vector<uint32_t> TreeEdges() const;
};

AlignmentForest BuildAlignmentForest(const ChunkGraph& graph, AlignmentTopology topology);

// Roots a forest given by its undirected edge set (ChunkGraph edge indices, which must form a
// forest) at the centre of each tree.
AlignmentForest RootForestAtCenters(const ChunkGraph& graph, const std::vector<uint32_t>& edges);

}  // namespace g3ar
