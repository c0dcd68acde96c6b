target_sources(g3ar PRIVATE
  proximity_graph.cc)
