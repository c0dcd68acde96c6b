# Evaluation: ATE, Chamfer distance, coverage, against ground truth on disk.
g3ar_add_library(eval
  SOURCES ground_truth.cc kd_tree.cc metrics.cc
  DEPS core estimators io
  PRIVATE_LIBRARIES nlohmann_json::nlohmann_json)
