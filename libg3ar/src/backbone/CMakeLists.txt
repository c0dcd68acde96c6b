# Backbones: the interface and prediction contract, the registry, the scheduler over devices, and
# the classical (chunk-local SfM) backbone.
g3ar_add_library(backbone
  SOURCES backbone.cc backbone_registry.cc chunk_prediction.cc chunk_scheduler.cc model_input.cc
          classical/classical_backbone.cc classical/incremental_mapper.cc
  DEPS core estimators features graph chunking
  PRIVATE_LIBRARIES opencv_core opencv_imgcodecs opencv_imgproc opencv_calib3d)
