target_sources(g3ar PRIVATE
  colmap_binary.cc
  colmap_text.cc
  exports.cc
  georeference.cc
  ply.cc)
