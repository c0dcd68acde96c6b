# File formats: COLMAP models (text, binary), PLY, LAS, nerfstudio transforms.json; CRSs (PROJ).
g3ar_add_library(io
  SOURCES colmap_binary.cc colmap_text.cc crs.cc exports.cc las.cc ply.cc
  DEPS core
  PRIVATE_LIBRARIES nlohmann_json::nlohmann_json PROJ::proj)
