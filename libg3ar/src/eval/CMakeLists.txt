target_sources(g3ar PRIVATE
  kd_tree.cc
  metrics.cc)
