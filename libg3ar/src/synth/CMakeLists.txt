target_sources(g3ar PRIVATE
  flight_plan.cc
  renderer.cc
  scene.cc
  survey.cc
  synthetic_chunks.cc)
