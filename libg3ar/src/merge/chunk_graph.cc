#include "g3ar/merge/chunk_graph.h"

#include <algorithm>
#include <numeric>
#include <unordered_map>

#include "g3ar/core/enum_names.h"
#include "g3ar/core/error.h"
#include "g3ar/core/union_find.h"

namespace g3ar {
namespace {

// Stronger first: eta, then overlap size, then index order (deterministic).
bool StrongerEdge(const ChunkGraphEdge& a, const ChunkGraphEdge& b) {
  if (a.eta != b.eta) return a.eta > b.eta;
  if (a.shared_images.size() != b.shared_images.size()) {
    return a.shared_images.size() > b.shared_images.size();
  }
  if (a.chunk_index1 != b.chunk_index1) return a.chunk_index1 < b.chunk_index1;
  return a.chunk_index2 < b.chunk_index2;
}

uint32_t OtherEnd(const ChunkGraphEdge& edge, uint32_t chunk_index) {
  return edge.chunk_index1 == chunk_index ? edge.chunk_index2 : edge.chunk_index1;
}

std::vector<uint32_t> MaximumSpanningForestEdges(const ChunkGraph& graph) {
  std::vector<uint32_t> sorted(graph.edges().size());
  std::iota(sorted.begin(), sorted.end(), 0);
  std::sort(sorted.begin(), sorted.end(), [&](uint32_t a, uint32_t b) {
    return StrongerEdge(graph.edges()[a], graph.edges()[b]);
  });
  UnionFind sets(graph.NumChunks());
  std::vector<uint32_t> selected;
  for (uint32_t e : sorted) {
    const ChunkGraphEdge& edge = graph.edges()[e];
    if (sets.Union(edge.chunk_index1, edge.chunk_index2)) selected.push_back(e);
  }
  return selected;
}

// Each chunk to the latest earlier chunk (by `position`) it overlaps.
std::vector<uint32_t> ChainEdges(const ChunkGraph& graph, const std::vector<double>& position) {
  const size_t n = graph.NumChunks();
  std::vector<uint32_t> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(),
                   [&](uint32_t a, uint32_t b) { return position[a] < position[b]; });
  std::vector<size_t> rank(n);
  for (size_t r = 0; r < n; ++r) rank[order[r]] = r;
  std::vector<uint32_t> selected;
  for (uint32_t chunk = 0; chunk < n; ++chunk) {
    // The latest earlier chunk it overlaps: its predecessor in the chain.
    int best_edge = -1;
    size_t best_rank = 0;
    for (uint32_t e : graph.IncidentEdges(chunk)) {
      const uint32_t other = OtherEnd(graph.edges()[e], chunk);
      if (rank[other] < rank[chunk] && (best_edge < 0 || rank[other] > best_rank)) {
        best_edge = static_cast<int>(e);
        best_rank = rank[other];
      }
    }
    if (best_edge >= 0) selected.push_back(static_cast<uint32_t>(best_edge));
  }
  return selected;
}

std::vector<uint32_t> TemporalChainEdges(const ChunkGraph& graph) {
  return ChainEdges(graph, graph.temporal_positions());
}

std::vector<uint32_t> ChunkOrderChainEdges(const ChunkGraph& graph) {
  std::vector<double> position(graph.NumChunks());
  std::iota(position.begin(), position.end(), 0.0);
  return ChainEdges(graph, position);
}

std::vector<uint32_t> SimilarityPathEdges(const ChunkGraph& graph) {
  const size_t n = graph.NumChunks();
  const auto& edges = graph.edges();
  std::vector<uint8_t> visited(n, 0);
  std::vector<uint32_t> selected;
  std::vector<uint32_t> sorted(edges.size());
  std::iota(sorted.begin(), sorted.end(), 0);
  std::sort(sorted.begin(), sorted.end(),
            [&](uint32_t a, uint32_t b) { return StrongerEdge(edges[a], edges[b]); });

  // Best edge from `chunk` to an unvisited chunk, or -1.
  const auto best_unvisited_edge = [&](uint32_t chunk) {
    int best = -1;
    for (uint32_t e : graph.IncidentEdges(chunk)) {
      if (visited[OtherEnd(edges[e], chunk)]) continue;
      if (best < 0 || StrongerEdge(edges[e], edges[best])) best = static_cast<int>(e);
    }
    return best;
  };

  for (uint32_t seed_edge : sorted) {
    const ChunkGraphEdge& seed = edges[seed_edge];
    if (visited[seed.chunk_index1] || visited[seed.chunk_index2]) continue;
    // Grow a path from the strongest edge of a new component, extending whichever end has the
    // stronger edge to an unvisited chunk. When both ends are stuck, the strongest edge from any
    // chunk of the path starts a side path (a pure Hamiltonian path may not exist).
    visited[seed.chunk_index1] = visited[seed.chunk_index2] = 1;
    selected.push_back(seed_edge);
    std::vector<uint32_t> members = {seed.chunk_index1, seed.chunk_index2};
    std::vector<uint32_t> ends = members;
    while (true) {
      int best_edge = -1;
      size_t best_end = 0;
      for (size_t k = 0; k < ends.size(); ++k) {
        const int e = best_unvisited_edge(ends[k]);
        if (e >= 0 && (best_edge < 0 || StrongerEdge(edges[e], edges[best_edge]))) {
          best_edge = e;
          best_end = k;
        }
      }
      bool branched = false;
      if (best_edge < 0) {
        for (uint32_t member : members) {
          const int e = best_unvisited_edge(member);
          if (e >= 0 && (best_edge < 0 || StrongerEdge(edges[e], edges[best_edge]))) {
            best_edge = e;
          }
        }
        if (best_edge < 0) break;
        branched = true;
      }
      const ChunkGraphEdge& edge = edges[best_edge];
      const uint32_t next = visited[edge.chunk_index1] ? edge.chunk_index2 : edge.chunk_index1;
      visited[next] = 1;
      selected.push_back(static_cast<uint32_t>(best_edge));
      members.push_back(next);
      if (branched) {
        ends.push_back(next);
      } else {
        ends[best_end] = next;
      }
    }
  }
  return selected;
}

}  // namespace

ChunkGraph::ChunkGraph(const std::vector<Chunk>& chunks, const ProximityGraph& graph) {
  CheckChunks(chunks);
  const size_t num_images = graph.NumImages();
  std::vector<int> partition_of(num_images, -1);
  std::vector<std::vector<uint32_t>> chunks_of(num_images);
  chunk_ids_.reserve(chunks.size());
  temporal_positions_.reserve(chunks.size());
  for (uint32_t k = 0; k < chunks.size(); ++k) {
    const Chunk& chunk = chunks[k];
    chunk_ids_.push_back(chunk.chunk_id);
    double sum = 0;
    for (image_t image : chunk.core_images) {
      G3AR_CHECK_ARG(image < num_images,
                     "chunk {}: image {} is outside the proximity graph's {} images",
                     chunk.chunk_id, image, num_images);
      partition_of[image] = static_cast<int>(k);
      sum += image;
    }
    temporal_positions_.push_back(sum / static_cast<double>(chunk.core_images.size()));
    for (image_t image : chunk.members) {
      G3AR_CHECK_ARG(image < num_images,
                     "chunk {}: image {} is outside the proximity graph's {} images",
                     chunk.chunk_id, image, num_images);
      chunks_of[image].push_back(k);
    }
  }

  std::unordered_map<uint64_t, std::vector<image_t>> shared;
  for (image_t image = 0; image < num_images; ++image) {
    const auto& owners = chunks_of[image];
    for (size_t a = 0; a < owners.size(); ++a) {
      for (size_t b = a + 1; b < owners.size(); ++b) {
        shared[PairKey(owners[a], owners[b])].push_back(image);
      }
    }
  }
  std::unordered_map<uint64_t, double> max_cross_weight;
  for (const ProximityEdge& edge : graph.edges()) {
    const int a = partition_of[edge.image_id1], b = partition_of[edge.image_id2];
    if (a < 0 || b < 0 || a == b) continue;
    double& best = max_cross_weight[PairKey(a, b)];
    best = std::max(best, edge.weight);
  }

  edges_.reserve(shared.size());
  for (auto& [key, images] : shared) {
    ChunkGraphEdge edge;
    edge.chunk_index1 = static_cast<uint32_t>(key >> 32);
    edge.chunk_index2 = static_cast<uint32_t>(key & 0xFFFFFFFFu);
    edge.shared_images = std::move(images);
    const auto it = max_cross_weight.find(key);
    edge.max_cross_weight = it == max_cross_weight.end() ? 0.0 : it->second;
    edge.eta = static_cast<double>(edge.shared_images.size()) * edge.max_cross_weight;
    edges_.push_back(std::move(edge));
  }
  std::sort(edges_.begin(), edges_.end(), [](const ChunkGraphEdge& a, const ChunkGraphEdge& b) {
    return a.chunk_index1 != b.chunk_index1 ? a.chunk_index1 < b.chunk_index1
                                            : a.chunk_index2 < b.chunk_index2;
  });
  adjacency_.assign(chunks.size(), {});
  for (uint32_t e = 0; e < edges_.size(); ++e) {
    adjacency_[edges_[e].chunk_index1].push_back(e);
    adjacency_[edges_[e].chunk_index2].push_back(e);
  }
}

int ChunkGraph::FindEdge(uint32_t chunk_index1, uint32_t chunk_index2) const {
  if (chunk_index1 >= NumChunks() || chunk_index2 >= NumChunks()) return -1;
  for (uint32_t e : adjacency_[chunk_index1]) {
    if (OtherEnd(edges_[e], chunk_index1) == chunk_index2) return static_cast<int>(e);
  }
  return -1;
}

const char* AlignmentTopologyName(AlignmentTopology topology) {
  switch (topology) {
    case AlignmentTopology::kMaximumSpanningTree:
      return "mst";
    case AlignmentTopology::kTemporalChain:
      return "temporal_chain";
    case AlignmentTopology::kSimilarityPath:
      return "similarity_path";
    case AlignmentTopology::kChunkOrderChain:
      return "chunk_chain";
  }
  return "unknown";
}

AlignmentTopology AlignmentTopologyFromName(const std::string& name) {
  return EnumFromName(name,
                      std::array{AlignmentTopology::kMaximumSpanningTree,
                                 AlignmentTopology::kTemporalChain,
                                 AlignmentTopology::kSimilarityPath,
                                 AlignmentTopology::kChunkOrderChain},
                      &AlignmentTopologyName, "alignment topology");
}

int AlignmentForest::MaxDepth() const {
  return depth.empty() ? 0 : *std::max_element(depth.begin(), depth.end());
}

std::vector<uint32_t> AlignmentForest::TreeEdges() const {
  std::vector<uint32_t> edges;
  for (uint32_t chunk : order) {
    if (parent_edge[chunk] >= 0) edges.push_back(static_cast<uint32_t>(parent_edge[chunk]));
  }
  return edges;
}

AlignmentForest RootForestAtCenters(const ChunkGraph& graph, const std::vector<uint32_t>& edges) {
  const size_t n = graph.NumChunks();
  std::vector<std::vector<std::pair<uint32_t, uint32_t>>> adjacency(n);  // (neighbour, edge)
  for (uint32_t e : edges) {
    G3AR_CHECK_ARG(e < graph.edges().size(), "forest edge {} out of range ({} edges)", e,
                   graph.edges().size());
    const ChunkGraphEdge& edge = graph.edges()[e];
    adjacency[edge.chunk_index1].emplace_back(edge.chunk_index2, e);
    adjacency[edge.chunk_index2].emplace_back(edge.chunk_index1, e);
  }

  AlignmentForest forest;
  forest.parent.assign(n, -1);
  forest.parent_edge.assign(n, -1);
  forest.depth.assign(n, -1);
  forest.component.assign(n, 0);

  // BFS over the forest from `start`; fills `distance`/`via` for the nodes it reaches and
  // returns them in visit order. Throws if the edges close a cycle.
  std::vector<int> distance(n, -1), via(n, -1), via_edge(n, -1);
  const auto bfs = [&](uint32_t start, std::vector<uint32_t>* visited_order) {
    visited_order->clear();
    distance[start] = 0;
    via[start] = -1;
    via_edge[start] = -1;
    visited_order->push_back(start);
    for (size_t head = 0; head < visited_order->size(); ++head) {
      const uint32_t chunk = (*visited_order)[head];
      for (const auto& [next, e] : adjacency[chunk]) {
        if (static_cast<int>(e) == via_edge[chunk]) continue;
        G3AR_CHECK_ARG(distance[next] < 0, "alignment edges contain a cycle through chunk {}",
                       graph.chunk_ids()[next]);
        distance[next] = distance[chunk] + 1;
        via[next] = static_cast<int>(chunk);
        via_edge[next] = static_cast<int>(e);
        visited_order->push_back(next);
      }
    }
  };
  const auto reset = [&](const std::vector<uint32_t>& nodes) {
    for (uint32_t node : nodes) distance[node] = via[node] = via_edge[node] = -1;
  };

  std::vector<uint8_t> assigned(n, 0);
  std::vector<uint32_t> nodes, scratch;
  for (uint32_t start = 0; start < n; ++start) {
    if (assigned[start]) continue;
    // Tree centre: the middle of a longest path (two sweeps), the smaller index on a tie.
    bfs(start, &nodes);
    const uint32_t far1 = nodes.back();
    reset(nodes);
    bfs(far1, &nodes);
    uint32_t far2 = nodes.back();
    std::vector<uint32_t> path;
    for (int node = static_cast<int>(far2); node >= 0; node = via[node]) {
      path.push_back(static_cast<uint32_t>(node));
    }
    reset(nodes);
    const size_t diameter = path.size() - 1;
    uint32_t root = path[diameter / 2];
    if (diameter % 2 == 1) root = std::min(root, path[diameter / 2 + 1]);

    bfs(root, &scratch);
    const uint32_t tree = static_cast<uint32_t>(forest.roots.size());
    forest.roots.push_back(root);
    for (uint32_t node : scratch) {
      assigned[node] = 1;
      forest.parent[node] = via[node];
      forest.parent_edge[node] = via_edge[node];
      forest.depth[node] = distance[node];
      forest.component[node] = tree;
      forest.order.push_back(node);
    }
    reset(scratch);
  }
  return forest;
}

AlignmentForest BuildAlignmentForest(const ChunkGraph& graph, AlignmentTopology topology) {
  switch (topology) {
    case AlignmentTopology::kMaximumSpanningTree:
      return RootForestAtCenters(graph, MaximumSpanningForestEdges(graph));
    case AlignmentTopology::kTemporalChain:
      return RootForestAtCenters(graph, TemporalChainEdges(graph));
    case AlignmentTopology::kSimilarityPath:
      return RootForestAtCenters(graph, SimilarityPathEdges(graph));
    case AlignmentTopology::kChunkOrderChain:
      return RootForestAtCenters(graph, ChunkOrderChainEdges(graph));
  }
  G3AR_THROW_ARG("unknown alignment topology");
}

}  // namespace g3ar
