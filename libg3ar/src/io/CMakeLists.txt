target_sources(g3ar PRIVATE
  colmap_text.cc
  ply.cc)
