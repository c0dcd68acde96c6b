# libFuzzer targets, one per reader of outside or workspace bytes (docs/reliability.md,
# "Fuzzing"); built with G3AR_BUILD_FUZZERS (Clang), run by scripts/fuzz.sh on the seed corpus
# tests/fuzz/make_seeds.py writes from a real run.
set(G3AR_FUZZ_TARGETS prediction features graph plan reconstruction colmap_text colmap_binary ply las
                      manifest_csv options_json exif workspace_records)
foreach(name IN LISTS G3AR_FUZZ_TARGETS)
  add_executable(g3ar_fuzz_${name} fuzz_${name}.cc)
  target_link_libraries(g3ar_fuzz_${name} PRIVATE g3ar::g3ar)
  target_link_options(g3ar_fuzz_${name} PRIVATE -fsanitize=fuzzer)
  set_target_properties(g3ar_fuzz_${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/fuzz)
endforeach()
# The TorchScript contract: with the TorchScript backbone only (libtorch, C++20 as g3ar_torch).
if(G3AR_WITH_TORCH)
  add_executable(g3ar_fuzz_torch_contract fuzz_torch_contract.cc)
  target_link_libraries(g3ar_fuzz_torch_contract PRIVATE g3ar::g3ar g3ar::g3ar_torch g3ar_torch::torch_cpu)
  target_include_directories(g3ar_fuzz_torch_contract PRIVATE ${PROJECT_SOURCE_DIR}/libg3ar/src)
  target_compile_definitions(g3ar_fuzz_torch_contract PRIVATE FMT_HEADER_ONLY)
  target_link_options(g3ar_fuzz_torch_contract PRIVATE -fsanitize=fuzzer)
  set_target_properties(g3ar_fuzz_torch_contract PROPERTIES CXX_STANDARD 20 RUNTIME_OUTPUT_DIRECTORY
                        ${PROJECT_BINARY_DIR}/fuzz BUILD_RPATH "${G3AR_TORCH_LIB_DIR}")
  list(APPEND G3AR_FUZZ_TARGETS torch_contract)
endif()
add_custom_target(g3ar_fuzzers)
list(TRANSFORM G3AR_FUZZ_TARGETS PREPEND g3ar_fuzz_ OUTPUT_VARIABLE fuzz_executables)
add_dependencies(g3ar_fuzzers ${fuzz_executables})

# What a fuzz run found (tests/fuzz/regressions/TARGET/, one file per input): replayed once by its
# target in the sanitized ctest (scripts/sanitize.sh), so a fixed reader stays fixed.
foreach(name IN LISTS G3AR_FUZZ_TARGETS)
  file(GLOB inputs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${name}/*)
  if(inputs)
    add_test(NAME "fuzz: ${name} reads its regression inputs cleanly" COMMAND g3ar_fuzz_${name} ${inputs})
  endif()
endforeach()
