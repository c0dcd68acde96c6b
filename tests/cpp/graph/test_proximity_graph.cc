#include <catch2/catch.hpp>

#include <cstring>
#include <fstream>
#include <tuple>

#include "g3ar/core/binary_io.h"
#include "g3ar/graph/graph_builder.h"
#include "g3ar/graph/proximity_graph.h"
#include "test_utils.h"

using namespace g3ar;
namespace fs = std::filesystem;
using Catch::Matchers::Contains;

namespace {

ProximityEdge Edge(image_t a, image_t b, EdgeKind kind, uint32_t inliers, double coverage) {
  return {a, b, kind, inliers, coverage, inliers * coverage};
}

}  // namespace

TEST_CASE("proximity graph edges, weights, kinds and components") {
  ProximityGraph graph(7);
  graph.AddEdge(Edge(1, 0, EdgeKind::kTemporal, 400, 0.5));
  graph.AddEdge(Edge(1, 2, EdgeKind::kRetrieval, 300, 0.9));
  graph.AddEdge(Edge(4, 5, EdgeKind::kPropagation, 250, 0.8));
  REQUIRE(graph.NumEdges() == 3);
  REQUIRE(graph.edges()[0].image_id1 == 0);  // stored with the smaller id first
  REQUIRE(graph.Weight(0, 1) == 200.0);
  REQUIRE(graph.Weight(2, 1) == 270.0);
  REQUIRE(graph.Weight(0, 2) == 0.0);
  REQUIRE(graph.IncidentEdges(1).size() == 2);
  REQUIRE(graph.CountByKind() == std::vector<size_t>{1, 1, 1, 0});
  const auto components = graph.Components();
  REQUIRE(components.size() == 4);
  REQUIRE(components[0] == std::vector<image_t>{0, 1, 2});
  REQUIRE(components[1] == std::vector<image_t>{4, 5});
  REQUIRE(components[2] == std::vector<image_t>{3});
  const auto labels = graph.ComponentLabels();
  REQUIRE(labels[5] == 1);
  REQUIRE(labels[6] == 3);
}

TEST_CASE("proximity graph rejects bad edges") {
  ProximityGraph graph(3);
  graph.AddEdge(Edge(0, 1, EdgeKind::kTemporal, 300, 1.0));
  REQUIRE_THROWS_WITH(graph.AddEdge(Edge(1, 0, EdgeKind::kRetrieval, 300, 1.0)), Contains("added twice"));
  REQUIRE_THROWS_WITH(graph.AddEdge(Edge(2, 2, EdgeKind::kTemporal, 300, 1.0)), Contains("to itself"));
  REQUIRE_THROWS_WITH(graph.AddEdge(Edge(0, 3, EdgeKind::kTemporal, 300, 1.0)), Contains("outside the graph"));
  ProximityEdge nan_edge = Edge(0, 2, EdgeKind::kTemporal, 300, 1.0);
  nan_edge.weight = NAN;
  REQUIRE_THROWS_WITH(graph.AddEdge(nan_edge), Contains("finite and >= 0"));
  REQUIRE_THROWS_WITH(EdgeKindFromName("spatial"), Contains("unknown edge kind"));
}

TEST_CASE("proximity graph save/load round-trips every edge field") {
  const auto dir = testing::FreshTempDir("graph");
  ProximityGraph graph(5);
  graph.AddEdge(Edge(0, 1, EdgeKind::kTemporal, 400, 0.5));
  graph.AddEdge(Edge(3, 1, EdgeKind::kReconnection, 123, 0.25));
  graph.Save(dir / "graph.bin");
  const ProximityGraph loaded = ProximityGraph::Load(dir / "graph.bin");
  REQUIRE(loaded.NumImages() == 5);
  REQUIRE(loaded.NumEdges() == 2);
  for (size_t e = 0; e < 2; ++e) {
    const ProximityEdge& a = graph.edges()[e];
    const ProximityEdge& b = loaded.edges()[e];
    REQUIRE(a.image_id1 == b.image_id1);
    REQUIRE(a.image_id2 == b.image_id2);
    REQUIRE(a.kind == b.kind);
    REQUIRE(a.num_inliers == b.num_inliers);
    REQUIRE(a.coverage == b.coverage);
    REQUIRE(a.weight == b.weight);
  }
  REQUIRE(loaded.FindEdge(1, 3).value() == 1);
}

TEST_CASE("a graph build result round-trips through its folder, every field") {
  GraphBuildResult result;
  result.graph = ProximityGraph(4);
  result.graph.AddEdge({0, 2, EdgeKind::kRetrieval, 120, 0.5, 60.0});
  result.graph.AddEdge({1, 3, EdgeKind::kPropagation, 40, 0.25, 10.0});
  result.inlier_matches[PairKey(0, 2)] = {{1, 2}, {5, 7}, {9, 4}};
  result.inlier_matches[PairKey(1, 3)] = {{0, 0}};
  result.weak_matches[PairKey(0, 1)] = {{3, 4}, {8, 1}};
  result.attempts = {{0, 2, EdgeKind::kRetrieval, 300, 120, 60.0, false}, {1, 3, EdgeKind::kPropagation, 90, 40, 10.0, true},
                     {0, 1, EdgeKind::kTemporal, 20, 0, 0.0, false}};
  result.stats.proposed = {3, 2, 1, 0};
  result.stats.verified = {0, 1, 1, 0};
  result.stats.pairs_tried = 3;
  result.stats.feature_seconds = 1.5;
  result.stats.verification_seconds = 2.25;
  result.stats.components = 2;
  const fs::path folder = testing::FreshTempDir("graph_result");
  SaveGraphBuildResult(result, folder);
  const GraphBuildResult loaded = LoadGraphBuildResult(folder);
  REQUIRE(loaded.graph.NumImages() == 4);
  REQUIRE(loaded.graph.NumEdges() == 2);
  for (size_t e = 0; e < 2; ++e) {
    const ProximityEdge &a = result.graph.edges()[e], &b = loaded.graph.edges()[e];
    REQUIRE(std::tie(a.image_id1, a.image_id2, a.kind, a.num_inliers, a.coverage, a.weight) ==
            std::tie(b.image_id1, b.image_id2, b.kind, b.num_inliers, b.coverage, b.weight));
  }
  REQUIRE(loaded.inlier_matches == result.inlier_matches);
  REQUIRE(loaded.weak_matches == result.weak_matches);
  REQUIRE(loaded.attempts.size() == result.attempts.size());
  for (size_t k = 0; k < result.attempts.size(); ++k) {
    const PairAttempt &a = result.attempts[k], &b = loaded.attempts[k];
    REQUIRE(std::tie(a.image_id1, a.image_id2, a.kind, a.num_matches, a.num_inliers, a.weight, a.guided) ==
            std::tie(b.image_id1, b.image_id2, b.kind, b.num_matches, b.num_inliers, b.weight, b.guided));
  }
  REQUIRE(loaded.stats.proposed == result.stats.proposed);
  REQUIRE(loaded.stats.verified == result.stats.verified);
  REQUIRE(loaded.stats.pairs_tried == 3);
  REQUIRE(loaded.stats.feature_seconds == 1.5);
  REQUIRE(loaded.stats.verification_seconds == 2.25);
  REQUIRE(loaded.stats.components == 2);
  // A pair that is both an edge and a weak pair is refused.
  GraphBuildResult twice = result;
  twice.weak_matches[PairKey(0, 2)] = {{1, 1}};
  SaveGraphBuildResult(twice, folder);
  REQUIRE_THROWS_WITH(LoadGraphBuildResult(folder), Catch::Contains("both an edge and a weak pair"));
  SaveGraphBuildResult(result, folder);
  // A damaged matches file is an error, not a silent empty result.
  {
    std::fstream file(folder / "matches.g3m", std::ios::in | std::ios::out | std::ios::binary);
    file.seekp(40);
    file.put('\x7f');
  }
  REQUIRE_THROWS_AS(LoadGraphBuildResult(folder), std::invalid_argument);
}

// Found by tests/fuzz (fuzz_graph): an image count below 2^32 was accepted, and a graph of 2^32
// isolated images asked for 100 GB before an edge was read.
TEST_CASE("a graph file claiming more images than g3ar reads is refused before anything is sized by it") {
  const auto dir = testing::FreshTempDir("graph_count");
  ProximityGraph(3).Save(dir / "graph.g3g");
  uint32_t version = 0;
  std::string payload = ReadBinaryFile(dir / "graph.g3g", "G3ARGRPH", 99, &version);
  for (const uint64_t claimed : {kMaxImages + 1, uint64_t{0xffffffff}}) {
    std::memcpy(payload.data(), &claimed, sizeof(claimed));  // num_images, the payload's first field
    WriteBinaryFile(dir / "damaged.g3g", "G3ARGRPH", version, payload);
    REQUIRE_THROWS_WITH(ProximityGraph::Load(dir / "damaged.g3g"), Contains("impossible image count"));
  }
  const uint64_t largest = kMaxImages;
  std::memcpy(payload.data(), &largest, sizeof(largest));
  WriteBinaryFile(dir / "largest.g3g", "G3ARGRPH", version, payload);
  REQUIRE(ProximityGraph::Load(dir / "largest.g3g").NumImages() == kMaxImages);
}
