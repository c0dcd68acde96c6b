# General estimators any stage may use: Sim(3) from correspondences, Sim(3) pose graph, bundle
# adjustment, triangulation, absolute pose (PnP).
g3ar_add_library(estimators
  SOURCES absolute_pose.cc bundle_adjustment.cc ceres_solve.cc pose_graph.cc sim3_solver.cc triangulation.cc
  DEPS core
  PRIVATE_LIBRARIES Ceres::ceres opencv_core opencv_calib3d)
