# The merge: chunk graph, alignment forest, Sim(3) per edge, composition, the streaming merge of
# predictions on disk, georeferencing.
g3ar_add_library(merge
  SOURCES chunk_assembler.cc chunk_graph.cc georeference.cc streaming_merge.cc
  DEPS core estimators graph chunking backbone
  PRIVATE_LIBRARIES opencv_core opencv_imgcodecs)
