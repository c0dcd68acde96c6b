# The global refinement: tracks over the whole reconstruction from the graph's verified matches,
# triangulation, rounds of global bundle adjustment with filtering and re-triangulation.
g3ar_add_library(refine
  SOURCES global_refinement.cc
  DEPS core estimators features)
