target_sources(g3ar PRIVATE
  backbone.cc
  chunk_scheduler.cc
  chunk_prediction.cc
  model_input.cc)
target_sources(g3ar PRIVATE
  classical/bundle_adjustment.cc
  classical/classical_backbone.cc
  classical/incremental_mapper.cc
  classical/tracks.cc)
