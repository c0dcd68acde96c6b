# Synthetic surveys with exact ground truth, their renderer and the simulated backbones.
g3ar_add_library(synth
  SOURCES covisibility.cc flight_plan.cc renderer.cc scene.cc simulated_backbone.cc survey.cc
          synthetic_chunks.cc
  DEPS core estimators graph chunking backbone merge io
  PRIVATE_LIBRARIES nlohmann_json::nlohmann_json opencv_core opencv_imgcodecs opencv_imgproc)
