# File formats: COLMAP models (text, binary), PLY, nerfstudio transforms.json.
g3ar_add_library(io
  SOURCES colmap_binary.cc colmap_text.cc exports.cc ply.cc
  DEPS core
  PRIVATE_LIBRARIES nlohmann_json::nlohmann_json)
