# Benchmarks print figures; they are built with the tests but not run by ctest.
add_executable(g3ar_bench_merge bench_merge.cc)
target_link_libraries(g3ar_bench_merge PRIVATE g3ar::g3ar)
add_executable(g3ar_bench_synth bench_synth.cc)
target_link_libraries(g3ar_bench_synth PRIVATE g3ar::g3ar)
add_executable(g3ar_bench_graph bench_graph.cc)
target_link_libraries(g3ar_bench_graph PRIVATE g3ar::g3ar)
