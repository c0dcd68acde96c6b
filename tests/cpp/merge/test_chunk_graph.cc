#include <set>

#include <catch2/catch.hpp>

#include "g3ar/merge/chunk_graph.h"

using namespace g3ar;
using Catch::Matchers::Contains;

namespace {

// Four chunks over twelve images (see the expected eta values below).
struct Layout {
  std::vector<Chunk> chunks;
  ProximityGraph graph{12};
};

Layout HandBuiltLayout() {
  Layout layout;
  layout.chunks = {
      {0, {0, 1, 2}, {0, 1, 2, 3, 4}},
      {1, {3, 4, 5}, {3, 4, 5, 2, 6}},
      {2, {6, 7, 8}, {6, 7, 8, 5, 9}},
      {3, {9, 10, 11}, {9, 10, 11, 2, 8}},
  };
  const auto add = [&](image_t a, image_t b, double w) {
    layout.graph.AddEdge({a, b, EdgeKind::kRetrieval, static_cast<uint32_t>(w), 1.0, w});
  };
  add(0, 1, 1000);  // inside P0: ignored by eta
  add(2, 3, 300);   // P0-P1
  add(1, 4, 500);   // P0-P1 (max)
  add(2, 9, 2000);  // P0-P3
  add(5, 6, 400);   // P1-P2
  add(8, 9, 350);   // P2-P3
  add(7, 10, 600);  // P2-P3 (max)
  add(0, 7, 900);   // P0-P2, but C0 and C2 share no image: no chunk edge
  return layout;
}

std::set<std::pair<uint32_t, uint32_t>> EdgePairs(const ChunkGraph& graph,
                                                  const std::vector<uint32_t>& edges) {
  std::set<std::pair<uint32_t, uint32_t>> pairs;
  for (uint32_t e : edges) pairs.emplace(graph.edges()[e].chunk_index1, graph.edges()[e].chunk_index2);
  return pairs;
}

}  // namespace

TEST_CASE("chunk graph: shared images and exact eta on a hand-built layout") {
  const Layout layout = HandBuiltLayout();
  const ChunkGraph graph(layout.chunks, layout.graph);
  REQUIRE(graph.NumChunks() == 4);
  REQUIRE(graph.edges().size() == 5);  // 01 03 12 13 23; 02 share nothing
  REQUIRE(graph.FindEdge(0, 2) == -1);
  const auto edge = [&](uint32_t a, uint32_t b) -> const ChunkGraphEdge& {
    const int e = graph.FindEdge(a, b);
    REQUIRE(e >= 0);
    return graph.edges()[e];
  };
  REQUIRE(edge(0, 1).shared_images == std::vector<image_t>{2, 3, 4});
  REQUIRE(edge(0, 1).eta == 3 * 500.0);
  REQUIRE(edge(0, 3).shared_images == std::vector<image_t>{2});
  REQUIRE(edge(0, 3).eta == 1 * 2000.0);
  REQUIRE(edge(1, 2).shared_images == std::vector<image_t>{5, 6});
  REQUIRE(edge(1, 2).eta == 2 * 400.0);
  REQUIRE(edge(1, 3).shared_images == std::vector<image_t>{2});
  REQUIRE(edge(1, 3).eta == 0.0);  // no proximity edge between P1 and P3
  REQUIRE(edge(2, 3).shared_images == std::vector<image_t>{8, 9});
  REQUIRE(edge(2, 3).eta == 2 * 600.0);
  REQUIRE(edge(2, 3).max_cross_weight == 600.0);
}

TEST_CASE("maximum spanning tree and its reference chunk") {
  const Layout layout = HandBuiltLayout();
  const ChunkGraph graph(layout.chunks, layout.graph);
  const AlignmentForest forest = BuildAlignmentForest(graph, AlignmentTopology::kMaximumSpanningTree);
  // Kruskal on eta: 03 (2000), 01 (1500), 23 (1200); 12 and 13 close cycles.
  REQUIRE(EdgePairs(graph, forest.TreeEdges()) ==
          std::set<std::pair<uint32_t, uint32_t>>{{0, 3}, {0, 1}, {2, 3}});
  // The tree is the path 1-0-3-2; its centres are 0 and 3, the smaller index is the reference.
  REQUIRE(forest.NumTrees() == 1);
  REQUIRE(forest.roots[0] == 0);
  REQUIRE(forest.parent[0] == -1);
  REQUIRE(forest.parent[1] == 0);
  REQUIRE(forest.parent[3] == 0);
  REQUIRE(forest.parent[2] == 3);
  REQUIRE(forest.MaxDepth() == 2);
  REQUIRE(forest.order.front() == 0);
}

TEST_CASE("ablation topologies on the same chunks") {
  const Layout layout = HandBuiltLayout();
  const ChunkGraph graph(layout.chunks, layout.graph);
  const AlignmentForest chain = BuildAlignmentForest(graph, AlignmentTopology::kTemporalChain);
  REQUIRE(EdgePairs(graph, chain.TreeEdges()) ==
          std::set<std::pair<uint32_t, uint32_t>>{{0, 1}, {1, 2}, {2, 3}});
  REQUIRE(chain.roots[0] == 1);  // centre of 0-1-2-3
  const AlignmentForest path = BuildAlignmentForest(graph, AlignmentTopology::kSimilarityPath);
  REQUIRE(path.TreeEdges().size() == 3);
  std::vector<int> degree(4, 0);
  for (uint32_t e : path.TreeEdges()) {
    ++degree[graph.edges()[e].chunk_index1];
    ++degree[graph.edges()[e].chunk_index2];
  }
  REQUIRE(*std::max_element(degree.begin(), degree.end()) == 2);  // a Hamiltonian path
  REQUIRE(EdgePairs(graph, path.TreeEdges()) ==
          std::set<std::pair<uint32_t, uint32_t>>{{0, 3}, {0, 1}, {2, 3}});
  REQUIRE(AlignmentTopologyFromName("temporal_chain") == AlignmentTopology::kTemporalChain);
}

TEST_CASE("the chunk-order chain follows the plan's order, not the images' temporal order") {
  // Plan order 0, 1, 2 over cores at image positions 6.5, 0.5 and 3.5; each pair shares an image.
  const std::vector<Chunk> chunks = {{0, {6, 7}, {6, 7, 0}}, {1, {0, 1}, {0, 1, 3}}, {2, {3, 4}, {3, 4, 6}}};
  const ChunkGraph graph(chunks, ProximityGraph(8));
  REQUIRE(graph.edges().size() == 3);
  const AlignmentForest temporal = BuildAlignmentForest(graph, AlignmentTopology::kTemporalChain);
  REQUIRE(EdgePairs(graph, temporal.TreeEdges()) == std::set<std::pair<uint32_t, uint32_t>>{{1, 2}, {0, 2}});
  const AlignmentForest ordered = BuildAlignmentForest(graph, AlignmentTopology::kChunkOrderChain);
  REQUIRE(EdgePairs(graph, ordered.TreeEdges()) == std::set<std::pair<uint32_t, uint32_t>>{{0, 1}, {1, 2}});
  REQUIRE(ordered.roots[0] == 1);
  REQUIRE(AlignmentTopologyFromName("chunk_chain") == AlignmentTopology::kChunkOrderChain);
}

TEST_CASE("disconnected chunks form separate trees, bad chunks are rejected") {
  std::vector<Chunk> chunks = {{0, {0, 1}, {0, 1, 2}}, {1, {2, 3}, {2, 3}}, {2, {4, 5}, {4, 5}}};
  ProximityGraph proximity(6);
  const ChunkGraph graph(chunks, proximity);
  const AlignmentForest forest = BuildAlignmentForest(graph, AlignmentTopology::kMaximumSpanningTree);
  REQUIRE(forest.NumTrees() == 2);
  REQUIRE(forest.component[0] == forest.component[1]);
  REQUIRE(forest.component[2] != forest.component[0]);
  REQUIRE(graph.edges()[0].eta == 0.0);

  chunks[1].core_images = {1, 3};
  chunks[1].members = {1, 3};
  REQUIRE_THROWS_WITH(ChunkGraph(chunks, proximity), Contains("core image of chunks 0 and 1"));
  chunks[1] = {1, {2, 3}, {3}};
  REQUIRE_THROWS_WITH(ChunkGraph(chunks, proximity), Contains("not among its members"));
  chunks[1] = {1, {2, 9}, {2, 9}};
  REQUIRE_THROWS_WITH(ChunkGraph(chunks, proximity), Contains("outside the proximity graph"));
}
