target_sources(g3ar PRIVATE
  retriever.cc)
