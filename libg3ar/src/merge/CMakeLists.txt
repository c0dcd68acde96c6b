target_sources(g3ar PRIVATE
  chunk_assembler.cc
  chunk_graph.cc
  pose_graph.cc
  sim3_solver.cc)
