# Chunking: METIS partitions grown to overlapping chunks, sequential baselines, rescue chunks.
g3ar_add_library(chunking
  SOURCES chunk.cc chunker.cc rescue.cc
  DEPS core graph retrieval
  PRIVATE_LIBRARIES ${G3AR_METIS_LIBRARY})
target_include_directories(g3ar_chunking SYSTEM PRIVATE ${G3AR_METIS_INCLUDE_DIR})
