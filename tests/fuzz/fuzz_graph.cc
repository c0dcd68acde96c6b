// The graph stage's result (graph/graph.g3g and graph/matches.g3m): the input holds both, each
// after a 4-byte length (fuzz::TakePart), so the matches are read against the graph they go with.
#include "fuzz_common.h"
#include "g3ar/graph/graph_builder.h"
#include "g3ar/graph/proximity_graph.h"

namespace {

// The image count of the graph part (payload's first field, after the header or the version byte).
uint64_t ClaimedImages(const g3ar::fuzz::Part& graph) {
  const size_t offset = graph.size >= 8 && std::memcmp(graph.data, "G3ARGRPH", 8) == 0 ? 24 : 1;
  uint64_t count = 0;
  if (graph.size >= offset + 8) std::memcpy(&count, graph.data + offset, 8);
  return count;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace g3ar;
  fuzz::Parts parts(data, size);
  const fuzz::Part graph = parts.Take();
  const fuzz::Part matches = parts.Rest();
  // A graph of up to kMaxImages isolated images is valid, and each such input costs the
  // adjacency of millions of images (240 MB at the limit): the fuzzer skips counts above 100,000
  // (-1: not kept in the corpus) to keep its pace. The limit itself is a unit test
  // (tests/cpp/graph/test_proximity_graph.cc), the counts above it are still fed and refused.
  const uint64_t claimed = ClaimedImages(graph);
  if (claimed > 100000 && claimed <= kMaxImages) return -1;
  const auto graph_path = fuzz::WriteContainer("graph/graph.g3g", "G3ARGRPH", graph.data, graph.size);
  fuzz::WriteContainer("graph/matches.g3m", "G3ARMTCH", matches.data, matches.size);
  fuzz::ExpectCleanOutcome([&] { ProximityGraph::Load(graph_path); });
  fuzz::ExpectCleanOutcome([&] { LoadGraphBuildResult(graph_path.parent_path()); });
  return 0;
}
