// The graph stage's result (graph/graph.g3g and graph/matches.g3m): the input holds both, each
// after a 4-byte length (fuzz::TakePart), so the matches are read against the graph they go with.
#include "fuzz_common.h"
#include "g3ar/graph/graph_builder.h"
#include "g3ar/graph/proximity_graph.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace g3ar;
  fuzz::Parts parts(data, size);
  const fuzz::Part graph = parts.Take();
  const fuzz::Part matches = parts.Rest();
  const auto graph_path = fuzz::WriteContainer("graph/graph.g3g", "G3ARGRPH", graph.data, graph.size);
  fuzz::WriteContainer("graph/matches.g3m", "G3ARMTCH", matches.data, matches.size);
  fuzz::ExpectCleanOutcome([&] { ProximityGraph::Load(graph_path); });
  fuzz::ExpectCleanOutcome([&] { LoadGraphBuildResult(graph_path.parent_path()); });
  return 0;
}
