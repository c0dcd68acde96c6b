# The merge: chunk graph, alignment forest, Sim(3) per edge, composition, the streaming merge of
# predictions on disk, georeferencing, then the global refinement (refine/).
g3ar_add_library(merge
  SOURCES chunk_assembler.cc chunk_graph.cc georeference.cc streaming_merge.cc
  DEPS core estimators graph chunking backbone refine
  PRIVATE_LIBRARIES opencv_core opencv_imgcodecs)
