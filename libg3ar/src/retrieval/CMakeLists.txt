# Retrieval: candidate pairs from global descriptors (VLAD) or GPS neighbours.
g3ar_add_library(retrieval
  SOURCES retriever.cc
  DEPS core features
  PRIVATE_LIBRARIES opencv_core)
