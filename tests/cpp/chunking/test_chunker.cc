#include <algorithm>
#include <cmath>
#include <cstring>
#include <numeric>
#include <random>
#include <map>
#include <set>

#include <catch2/catch.hpp>

#include "g3ar/chunking/chunker.h"
#include "g3ar/core/binary_io.h"
#include "g3ar/merge/chunk_graph.h"
#include "test_utils.h"

using namespace g3ar;
using Catch::Matchers::Contains;

namespace {

// A 30 x 30 grid of images linked to neighbours within 2 cells (weight falls with distance),
// a 40-image chain, a 12-image clique, a 100-image chain of zero weights, and 3 isolated images.
ProximityGraph TestGraph() {
  const int side = 30;
  ProximityGraph graph(side * side + 40 + 12 + 100 + 3);
  for (int y = 0; y < side; ++y) {
    for (int x = 0; x < side; ++x) {
      for (int dy = 0; dy <= 2; ++dy) {
        for (int dx = -2; dx <= 2; ++dx) {
          if ((dy == 0 && dx <= 0) || x + dx < 0 || x + dx >= side || y + dy >= side) continue;
          const double d = std::hypot(dx, dy);
          if (d > 2.01) continue;
          const double weight = 1000.0 / d;
          graph.AddEdge({static_cast<image_t>(y * side + x), static_cast<image_t>((y + dy) * side + x + dx),
                         EdgeKind::kRetrieval, static_cast<uint32_t>(weight), 1.0, weight});
        }
      }
    }
  }
  image_t base = side * side;
  for (image_t i = 0; i + 1 < 40; ++i) graph.AddEdge({base + i, base + i + 1, EdgeKind::kTemporal, 500, 1.0, 500});
  base += 40;
  for (image_t i = 0; i < 12; ++i) {
    for (image_t j = i + 1; j < 12; ++j) graph.AddEdge({base + i, base + j, EdgeKind::kRetrieval, 300, 1.0, 300});
  }
  base += 12;
  for (image_t i = 0; i + 1 < 100; ++i) graph.AddEdge({base + i, base + i + 1, EdgeKind::kTemporal, 0, 0.0, 0.0});
  return graph;
}

}  // namespace

TEST_CASE("METIS chunk plans cover every image once within the budgets") {
  const ProximityGraph graph = TestGraph();
  const ChunkPlan plan = Chunker().Plan(graph);  // b_p 75, b_c 95
  REQUIRE_NOTHROW(plan.Check());
  std::vector<int> count(graph.NumImages(), 0);
  for (const Chunk& chunk : plan.chunks) {
    REQUIRE(chunk.core_images.size() <= 75);
    REQUIRE(chunk.members.size() <= 95);
    for (image_t image : chunk.core_images) ++count[image];
  }
  for (int c : count) REQUIRE(c == 1);
  // Every chunk of a component cut into several shares images with another chunk.
  const ChunkGraph chunk_graph(plan.chunks, graph);
  std::vector<int> degree(plan.chunks.size(), 0);
  for (const ChunkGraphEdge& edge : chunk_graph.edges()) {
    ++degree[edge.chunk_index1];
    ++degree[edge.chunk_index2];
  }
  std::map<uint32_t, int> chunks_per_component;
  for (const ChunkStats& s : plan.stats) ++chunks_per_component[s.component];
  for (size_t k = 0; k < plan.chunks.size(); ++k) {
    if (chunks_per_component[plan.stats[k].component] > 1 && plan.stats[k].method == PartitionMethod::kMetis) {
      CAPTURE(k);
      REQUIRE(degree[k] >= 1);
    }
  }
}

TEST_CASE("components within budget stay whole, unusable adjacency splits sequentially") {
  const ProximityGraph graph = TestGraph();
  const ChunkPlan plan = Chunker().Plan(graph);
  const auto components = graph.Components();  // grid, zero-weight chain, 40-chain, clique, 3 singles
  REQUIRE(components.size() == 7);
  std::map<uint32_t, std::vector<size_t>> by_component;
  for (size_t k = 0; k < plan.chunks.size(); ++k) by_component[plan.stats[k].component].push_back(k);
  // The grid (900 images) is cut by METIS into at least 12 partitions.
  REQUIRE(components[0].size() == 900);
  REQUIRE(by_component[0].size() >= 12);
  for (size_t k : by_component[0]) REQUIRE(plan.stats[k].method == PartitionMethod::kMetis);
  // The 100-image chain of zero weights: sequential halves of consecutive images.
  REQUIRE(components[1].size() == 100);
  REQUIRE(by_component[1].size() == 2);
  for (size_t k : by_component[1]) {
    REQUIRE(plan.stats[k].method == PartitionMethod::kSequential);
    const auto& core = plan.chunks[k].core_images;
    REQUIRE(core.back() - core.front() + 1 == core.size());
  }
  // The 40-chain, the clique and the isolated images fit and stay whole.
  for (uint32_t c = 2; c < 7; ++c) {
    REQUIRE(by_component[c].size() == 1);
    REQUIRE(plan.stats[by_component[c][0]].method == PartitionMethod::kWholeComponent);
    REQUIRE(plan.chunks[by_component[c][0]].core_images.size() == components[c].size());
  }
}

TEST_CASE("weighted METIS cuts less proximity than a sequential split, deterministically") {
  const ProximityGraph graph = TestGraph();
  const ChunkPlan metis = Chunker().Plan(graph);
  const ChunkPlan again = Chunker().Plan(graph);
  REQUIRE(metis.chunks.size() == again.chunks.size());
  for (size_t k = 0; k < metis.chunks.size(); ++k) REQUIRE(metis.chunks[k].members == again.chunks[k].members);
  double metis_cut = 0;
  for (size_t k = 0; k < metis.chunks.size(); ++k) {
    if (metis.stats[k].component == 0) metis_cut += metis.stats[k].cut_weight;
  }
  // Sequential rows of the grid into parts of <= 75 images (the same part count).
  size_t parts = 0;
  for (const ChunkStats& s : metis.stats) parts += s.component == 0;
  std::vector<int> part_of(900);
  for (int i = 0; i < 900; ++i) part_of[i] = static_cast<int>(i * parts / 900);
  double sequential_cut = 0;
  for (const ProximityEdge& edge : graph.edges()) {
    if (edge.image_id2 < 900 && part_of[edge.image_id1] != part_of[edge.image_id2]) sequential_cut += 2 * edge.weight;
  }
  CAPTURE(metis_cut, sequential_cut, parts);
  REQUIRE(metis_cut < 0.9 * sequential_cut);
}

TEST_CASE("expansion adds the highest-proximity outside neighbours") {
  // A chain 0-1-...-9 with weights rising along it; budgets 5 / 6.
  ProximityGraph graph(10);
  for (image_t i = 0; i + 1 < 10; ++i) graph.AddEdge({i, i + 1, EdgeKind::kTemporal, 0, 1.0, 100.0 + i});
  graph.AddEdge({0, 9, EdgeKind::kRetrieval, 0, 1.0, 50.0});
  ChunkerOptions options;
  options.partition_budget = 5;
  options.chunk_budget = 6;
  const ChunkPlan plan = Chunker(options).Plan(graph);
  REQUIRE(plan.chunks.size() == 2);
  for (size_t k = 0; k < 2; ++k) {
    const Chunk& chunk = plan.chunks[k];
    REQUIRE(chunk.members.size() == 6);
    REQUIRE(plan.stats[k].expanded == 1);
    // The added member is the outside neighbour with the largest weight to the core.
    const image_t added = chunk.members.back();
    double best = 0, added_weight = 0;
    for (image_t core : chunk.core_images) {
      for (image_t other = 0; other < 10; ++other) {
        if (std::find(chunk.core_images.begin(), chunk.core_images.end(), other) != chunk.core_images.end()) continue;
        best = std::max(best, graph.Weight(core, other));
        if (other == added) added_weight = std::max(added_weight, graph.Weight(core, other));
      }
    }
    REQUIRE(added_weight == best);
  }
}

TEST_CASE("chunk plans round-trip, bad options and files are rejected") {
  const auto dir = testing::FreshTempDir("plan");
  const ChunkPlan plan = Chunker().Plan(TestGraph());
  plan.Save(dir / "plan.bin");
  const ChunkPlan loaded = ChunkPlan::Load(dir / "plan.bin");
  REQUIRE(loaded.num_images == plan.num_images);
  REQUIRE(loaded.chunks.size() == plan.chunks.size());
  for (size_t k = 0; k < plan.chunks.size(); ++k) {
    REQUIRE(loaded.chunks[k].chunk_id == plan.chunks[k].chunk_id);
    REQUIRE(loaded.chunks[k].core_images == plan.chunks[k].core_images);
    REQUIRE(loaded.chunks[k].members == plan.chunks[k].members);
    REQUIRE(loaded.stats[k].component == plan.stats[k].component);
    REQUIRE(loaded.stats[k].method == plan.stats[k].method);
    REQUIRE(loaded.stats[k].internal_weight == plan.stats[k].internal_weight);
    REQUIRE(loaded.stats[k].cut_weight == plan.stats[k].cut_weight);
    REQUIRE(loaded.stats[k].expanded == plan.stats[k].expanded);
  }
  ChunkerOptions bad;
  bad.chunk_budget = 10;
  REQUIRE_THROWS_WITH(Chunker(bad), Contains("chunk_budget (10) must be >= partition_budget (75)"));
  ChunkPlan broken = plan;
  broken.chunks[0].core_images.pop_back();
  REQUIRE_THROWS_WITH(broken.Check(), Contains("1 of 1055 images are in no chunk's core"));
}

TEST_CASE("sequential chunks: fixed size and overlap along image order") {
  const ChunkPlan plan = SequentialChunks(250);
  // step 60: members [0,95) [60,155) [120,215) [180,250)
  REQUIRE(plan.chunks.size() == 4);
  REQUIRE(plan.chunks[1].members.front() == 60);
  REQUIRE(plan.chunks[1].members.size() == 95);
  REQUIRE(plan.chunks[1].core_images.size() == 60);
  REQUIRE(plan.chunks[3].members.size() == 70);
  REQUIRE(plan.chunks[3].core_images.back() == 249);
  std::vector<image_t> shared;
  std::set_intersection(plan.chunks[0].members.begin(), plan.chunks[0].members.end(),
                        plan.chunks[1].members.begin(), plan.chunks[1].members.end(), std::back_inserter(shared));
  REQUIRE(shared.size() == 35);
  REQUIRE_THROWS_WITH(SequentialChunks(10, {10, 10}), Contains("overlap < chunk_size"));
}

TEST_CASE("sequential chunks over a given order, the order must be a permutation") {
  std::vector<image_t> order(130);
  std::iota(order.begin(), order.end(), 0);
  std::mt19937_64 rng(3);
  std::shuffle(order.begin(), order.end(), rng);
  const ChunkPlan plan = SequentialChunks(order, {50, 20});
  // step 30: windows [0,50) [30,80) [60,110) [90,130) of the order
  REQUIRE(plan.chunks.size() == 4);
  REQUIRE(plan.chunks[1].members == std::vector<image_t>(order.begin() + 30, order.begin() + 80));
  REQUIRE(plan.chunks[1].core_images == std::vector<image_t>(order.begin() + 30, order.begin() + 60));
  REQUIRE(plan.chunks[3].core_images == std::vector<image_t>(order.begin() + 90, order.end()));
  std::vector<image_t> with_duplicate = order;
  with_duplicate[5] = with_duplicate[6];
  REQUIRE_THROWS_WITH(SequentialChunks(with_duplicate, {50, 20}), Contains("not a permutation"));
  REQUIRE_THROWS_WITH(SequentialChunks(std::vector<image_t>{0, 1, 7}, {2, 1}), Contains("not a permutation"));
}

TEST_CASE("similarity order walks a line from its end and jumps between separate groups") {
  // Images on a line at x_i = i + 0.02 i^2 (spacing grows with i), under shuffled ids; each lists
  // its 4 nearest by score -distance. The widest gap is at the top end, so the path starts there
  // and must walk down the line one neighbour at a time.
  const size_t n = 60;
  std::vector<image_t> id_of(n);
  std::iota(id_of.begin(), id_of.end(), 0);
  std::mt19937_64 rng(11);
  std::shuffle(id_of.begin(), id_of.end(), rng);
  std::vector<double> x(n);
  for (size_t i = 0; i < n; ++i) x[id_of[i]] = i + 0.02 * i * i;
  const auto neighbours_of = [&](const std::vector<double>& positions, size_t k) {
    std::vector<std::vector<ScoredImage>> lists(positions.size());
    for (size_t a = 0; a < positions.size(); ++a) {
      for (size_t b = 0; b < positions.size(); ++b) {
        if (a != b) lists[a].push_back({static_cast<image_t>(b), -std::abs(positions[a] - positions[b])});
      }
      std::sort(lists[a].begin(), lists[a].end(),
                [](const ScoredImage& p, const ScoredImage& q) { return p.score > q.score; });
      lists[a].resize(k);
    }
    return lists;
  };
  const std::vector<image_t> order = SimilarityOrder(neighbours_of(x, 4));
  REQUIRE(order.size() == n);
  for (size_t i = 0; i < n; ++i) REQUIRE(order[i] == id_of[n - 1 - i]);

  // Two groups far apart that no list links: every image once, each group contiguous.
  std::vector<double> two(40);
  for (size_t i = 0; i < 40; ++i) two[i] = i < 20 ? i * (1.0 + 0.01 * i) : 1000.0 + i;
  const std::vector<image_t> jumped = SimilarityOrder(neighbours_of(two, 3));
  REQUIRE(std::set<image_t>(jumped.begin(), jumped.end()).size() == 40);
  size_t switches = 0;
  for (size_t i = 1; i < jumped.size(); ++i) switches += (jumped[i] < 20) != (jumped[i - 1] < 20);
  REQUIRE(switches == 1);
  REQUIRE_THROWS_WITH(SimilarityOrder({{{5, 1.0}}}), Contains("lists image 5"));
  REQUIRE_THROWS_WITH(SimilarityOrder({{{1, NAN}}, {}}), Contains("scores image 1"));
  REQUIRE(ChunkingMethodFromName("similarity") == ChunkingMethod::kSimilarity);
  REQUIRE_THROWS_WITH(ChunkingMethodFromName("random"), Contains("graph | sequential | similarity"));
}

// Found by tests/fuzz (fuzz_plan): the image count of a plan sized its coverage check before the
// chunks were compared with it, so a damaged count asked for gigabytes (or more than exist).
TEST_CASE("a chunk plan claiming more images than its chunks hold is refused before anything is sized by it") {
  const auto dir = testing::FreshTempDir("plan_count");
  Chunker().Plan(TestGraph()).Save(dir / "plan.bin");
  uint32_t version = 0;
  std::string payload = ReadBinaryFile(dir / "plan.bin", "G3ARPLAN", 99, &version);
  for (const uint64_t claimed : {uint64_t{1056}, uint64_t{1} << 62}) {  // the graph has 1,055 images
    std::memcpy(payload.data(), &claimed, sizeof(claimed));  // num_images, the payload's first field
    WriteBinaryFile(dir / "damaged.bin", "G3ARPLAN", version, payload);
    REQUIRE_THROWS_AS(ChunkPlan::Load(dir / "damaged.bin"), std::invalid_argument);
    REQUIRE_THROWS_WITH(ChunkPlan::Load(dir / "damaged.bin"), Contains(claimed == 1056 ? "1 of 1056 images are in no chunk's core"
                                                                                 : "of 4611686018427387904 images"));
  }
}
