# METIS ships no CMake config (and the FindMETIS that Ceres' config brings defines a broken
# METIS::METIS): the imported target g3ar::metis, found by name. Included by the build and by the
# installed g3arConfig.cmake, so a consumer finds METIS where its own system keeps it (the
# exported targets name g3ar::metis, not the path of this machine's library).
if(NOT TARGET g3ar::metis)
  find_path(G3AR_METIS_INCLUDE_DIR metis.h)
  find_library(G3AR_METIS_LIBRARY metis)
  if(G3AR_METIS_INCLUDE_DIR AND G3AR_METIS_LIBRARY)
    add_library(g3ar::metis UNKNOWN IMPORTED)
    set_target_properties(g3ar::metis PROPERTIES IMPORTED_LOCATION "${G3AR_METIS_LIBRARY}"
                                                 INTERFACE_INCLUDE_DIRECTORIES "${G3AR_METIS_INCLUDE_DIR}")
  endif()
endif()
