# The pipeline: orchestrates the stages over a workspace, records them; the command line.
g3ar_add_library(pipeline
  SOURCES command_line.cc commands.cc inference.cc merge_report.cc pipeline.cc pipeline_options.cc thread_limit.cc workspace.cc
  DEPS core features retrieval graph chunking backbone merge io eval synth
  PRIVATE_LIBRARIES nlohmann_json::nlohmann_json opencv_core $<BUILD_INTERFACE:CLI11::CLI11>)
