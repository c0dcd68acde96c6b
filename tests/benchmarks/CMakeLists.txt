# Benchmarks print figures; they are built with the tests but not run by ctest.
add_executable(g3ar_bench_merge bench_merge.cc)
target_link_libraries(g3ar_bench_merge PRIVATE g3ar::g3ar)
add_executable(g3ar_bench_synth bench_synth.cc)
target_link_libraries(g3ar_bench_synth PRIVATE g3ar::g3ar)
add_executable(g3ar_bench_graph bench_graph.cc)
target_link_libraries(g3ar_bench_graph PRIVATE g3ar::g3ar)
# The descriptor search's implementations against each other (features/nearest_neighbours.h).
add_executable(g3ar_bench_matching bench_matching.cc)
target_link_libraries(g3ar_bench_matching PRIVATE g3ar::g3ar)
target_include_directories(g3ar_bench_matching PRIVATE ${PROJECT_SOURCE_DIR}/libg3ar/src)
if(G3AR_WITH_TORCH)
  # Used by bench_backbone_overhead.py: the C++ side of the TorchScript backbone, per chunk.
  add_executable(g3ar_bench_torch bench_torch.cc)
  target_link_libraries(g3ar_bench_torch PRIVATE g3ar::g3ar_torch)
  set_target_properties(g3ar_bench_torch PROPERTIES BUILD_RPATH "${G3AR_TORCH_LIB_DIR}")
endif()
add_executable(g3ar_bench_classical bench_classical.cc)
target_link_libraries(g3ar_bench_classical PRIVATE g3ar::g3ar)
