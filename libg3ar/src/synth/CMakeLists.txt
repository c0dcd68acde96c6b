target_sources(g3ar PRIVATE
  covisibility.cc
  flight_plan.cc
  renderer.cc
  scene.cc
  simulated_backbone.cc
  survey.cc
  synthetic_chunks.cc)
