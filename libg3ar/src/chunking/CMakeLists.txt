target_sources(g3ar PRIVATE
  chunk.cc
  chunker.cc)
