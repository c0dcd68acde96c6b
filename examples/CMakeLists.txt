add_executable(g3ar_merge_demo merge_demo/main.cc)
target_link_libraries(g3ar_merge_demo PRIVATE g3ar::g3ar)
