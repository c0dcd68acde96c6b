target_sources(g3ar PRIVATE
  synthetic_chunks.cc)
