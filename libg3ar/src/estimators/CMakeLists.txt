# General estimators any stage may use: Sim(3) from correspondences, Sim(3) pose graph, bundle
# adjustment, triangulation.
g3ar_add_library(estimators
  SOURCES bundle_adjustment.cc pose_graph.cc sim3_solver.cc triangulation.cc
  DEPS core
  PRIVATE_LIBRARIES Ceres::ceres)
