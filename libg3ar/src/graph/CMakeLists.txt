target_sources(g3ar PRIVATE
  graph_builder.cc
  proximity_graph.cc
  verification.cc)
