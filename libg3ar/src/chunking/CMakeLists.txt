# Chunking: METIS partitions grown to overlapping chunks, sequential baselines, rescue chunks.
g3ar_add_library(chunking
  SOURCES chunk.cc chunker.cc rescue.cc
  DEPS core graph retrieval
  PRIVATE_LIBRARIES g3ar::metis)
