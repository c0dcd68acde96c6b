target_sources(g3ar PRIVATE
  backbone.cc
  chunk_scheduler.cc
  chunk_prediction.cc
  model_input.cc)
