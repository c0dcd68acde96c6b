# The verified proximity graph: candidates, fundamental-matrix verification, w_ij.
g3ar_add_library(graph
  SOURCES graph_builder.cc graph_executor.cc graph_shards.cc proximity_graph.cc verification.cc
  DEPS core features retrieval
  PRIVATE_LIBRARIES opencv_core opencv_calib3d)
