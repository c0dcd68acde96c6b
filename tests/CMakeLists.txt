find_package(Catch2 2 REQUIRED)
include(Catch)

# One test executable per stage folder, so a failure names its stage.
function(g3ar_add_test_suite stage)
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/${stage}/*.cc)
  add_executable(g3ar_test_${stage} ${sources} ${CMAKE_CURRENT_SOURCE_DIR}/cpp/temp_dirs.cc)
  target_link_libraries(g3ar_test_${stage} PRIVATE g3ar::g3ar Catch2::Catch2WithMain)
  target_include_directories(g3ar_test_${stage} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/cpp)
  # The real photos of ../shared/data (tests that need them warn and pass when it is absent).
  target_compile_definitions(g3ar_test_${stage} PRIVATE G3AR_SHARED_DATA_DIR="${PROJECT_SOURCE_DIR}/../shared/data")
  # --warn NoTests: a name ctest cannot pass back whole (a ';' splits it) matches nothing, and
  # Catch then fails instead of passing having run no test (14 such cases ran in no CI until this).
  catch_discover_tests(g3ar_test_${stage} TEST_PREFIX "${stage}: " EXTRA_ARGS --warn NoTests
                       PROPERTIES ENVIRONMENT "G3AR_TEST_TMP=${CMAKE_CURRENT_BINARY_DIR}/tmp")
endfunction()

foreach(stage core estimators features retrieval backbone graph chunking refine merge io eval synth pipeline)
  g3ar_add_test_suite(${stage})
endforeach()
target_link_libraries(g3ar_test_synth PRIVATE opencv_features2d opencv_calib3d opencv_imgproc)
target_link_libraries(g3ar_test_io PRIVATE nlohmann_json::nlohmann_json)
target_link_libraries(g3ar_test_pipeline PRIVATE opencv_imgcodecs)  # the sparse points' colours against the photos
target_link_libraries(g3ar_test_features PRIVATE opencv_imgcodecs)  # images with keypoints at known places
# The features suite also tests the internal nearest-neighbour kernels directly.
target_include_directories(g3ar_test_features PRIVATE ${PROJECT_SOURCE_DIR}/libg3ar/src)
# The estimators suite tests the internal Ceres solve wrapper (estimators/ceres_solve.h) directly.
target_include_directories(g3ar_test_estimators PRIVATE ${PROJECT_SOURCE_DIR}/libg3ar/src)
target_link_libraries(g3ar_test_estimators PRIVATE Ceres::ceres)

# examples/cpp_consumer: install this build into a prefix, then configure, build and run an
# outside project that only knows find_package(g3ar).
add_test(NAME "install: cpp_consumer builds against the installed package"
  COMMAND ${CMAKE_COMMAND}
    -DG3AR_BUILD_DIR=${PROJECT_BINARY_DIR}
    -DCONSUMER_SOURCE_DIR=${PROJECT_SOURCE_DIR}/examples/cpp_consumer -DWITH_TORCH=${G3AR_WITH_TORCH}
    -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/consumer
    -DGENERATOR=${CMAKE_GENERATOR}
    -P ${CMAKE_CURRENT_SOURCE_DIR}/cmake/consumer_test.cmake)

add_subdirectory(benchmarks)

# The stage order (libg3ar/CMakeLists.txt): every #include of libg3ar/ names a stage its own
# stage declares (directly or through those), so the stage folders form no cycle; and the checker
# itself finds a backwards include and a cycle in a tree made for it.
find_package(Python3 REQUIRED COMPONENTS Interpreter)
add_test(NAME "layering: libg3ar's includes follow the stage order"
         COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/layering/check_stage_order.py
                 --stages ${PROJECT_BINARY_DIR}/g3ar_stages.txt --root ${PROJECT_SOURCE_DIR}/libg3ar)
add_test(NAME "layering: the checker finds a backwards include and a cycle"
         COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/layering/check_stage_order.py --self-test)

# Every public header compiles on its own: one translation unit per header, built with the tests.
file(GLOB_RECURSE public_headers RELATIVE ${PROJECT_SOURCE_DIR}/libg3ar/include
     CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/libg3ar/include/g3ar/*.h)
set(header_check_sources)
foreach(header IN LISTS public_headers)
  string(REPLACE "/" "_" stem ${header})
  set(source ${CMAKE_CURRENT_BINARY_DIR}/header_check/${stem}.cc)
  file(CONFIGURE OUTPUT ${source} CONTENT "#include <${header}>\n")
  list(APPEND header_check_sources ${source})
endforeach()
add_library(g3ar_header_check OBJECT ${header_check_sources})
target_link_libraries(g3ar_header_check PRIVATE g3ar::g3ar)

# The g3ar command.
add_test(NAME "cli: g3ar info lists the presets" COMMAND g3ar_cli info)
set_tests_properties("cli: g3ar info lists the presets" PROPERTIES
                     PASS_REGULAR_EXPRESSION "tiny +67 images.*small +411 images.*city +1967 images.*large +5560 images")
add_test(NAME "cli: g3ar synth writes the tiny dataset"
         COMMAND g3ar_cli synth --preset tiny --seed 2 --out ${CMAKE_CURRENT_BINARY_DIR}/cli_tiny --point-spacing 2)
set_tests_properties("cli: g3ar synth writes the tiny dataset" PROPERTIES
                     PASS_REGULAR_EXPRESSION "synth: 67 images, 2 flights")
add_test(NAME "cli: g3ar synth rejects an unknown preset"
         COMMAND g3ar_cli synth --preset huge --out ${CMAKE_CURRENT_BINARY_DIR}/cli_none)
set_tests_properties("cli: g3ar synth rejects an unknown preset" PROPERTIES
                     PASS_REGULAR_EXPRESSION "error: unknown survey preset 'huge'")

# The TorchScript backbone: its own executable, so only it loads libtorch.
if(G3AR_WITH_TORCH)
  file(GLOB torch_test_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/torch/*.cc)
  add_executable(g3ar_test_torch ${torch_test_sources} ${CMAKE_CURRENT_SOURCE_DIR}/cpp/temp_dirs.cc)
  target_link_libraries(g3ar_test_torch PRIVATE g3ar::g3ar_torch g3ar_torch::torch_cpu opencv_imgcodecs
                                                Catch2::Catch2WithMain)
  target_include_directories(g3ar_test_torch PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/cpp)
  target_compile_definitions(g3ar_test_torch PRIVATE FMT_HEADER_ONLY)  # see libg3ar/CMakeLists.txt
  set_target_properties(g3ar_test_torch PROPERTIES CXX_STANDARD 20 BUILD_RPATH "${G3AR_TORCH_LIB_DIR}")
  catch_discover_tests(g3ar_test_torch TEST_PREFIX "torch: " EXTRA_ARGS --warn NoTests
                       PROPERTIES ENVIRONMENT "G3AR_TEST_TMP=${CMAKE_CURRENT_BINARY_DIR}/tmp")
endif()
