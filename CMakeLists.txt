cmake_minimum_required(VERSION 3.25)
project(g3ar VERSION 0.1.0 DESCRIPTION "Graph-guided neural visual geometry for aerial registration"
        LANGUAGES CXX)

if(PROJECT_IS_TOP_LEVEL AND NOT SKBUILD)
  set(_g3ar_default_tests ON)
else()
  set(_g3ar_default_tests OFF)
endif()
option(G3AR_BUILD_TESTS "Build the Catch2 tests, benchmarks and the install/consumer test"
       ${_g3ar_default_tests})
option(G3AR_BUILD_PYTHON "Build the pybind11 module g3ar._core" OFF)
option(G3AR_BUILD_EXAMPLES "Build the example programs" ${PROJECT_IS_TOP_LEVEL})
option(G3AR_WITH_TORCH "Build the TorchScript backbone against libtorch" OFF)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
# ccache, when installed (scripts/setup.sh installs it): the C++ build (build/cpp) and pip's build
# of the Python module (build/python-*) compile the same library sources with the same flags, so
# the second build takes the first one's objects (scripts/build.sh and test.sh set CCACHE_BASEDIR
# to the checkout, so the two build folders' paths do not tell the objects apart).
option(G3AR_CCACHE "Compile through ccache when it is found" ON)
if(G3AR_CCACHE AND NOT CMAKE_CXX_COMPILER_LAUNCHER)
  find_program(G3AR_CCACHE_PROGRAM ccache)
  if(G3AR_CCACHE_PROGRAM)
    set(CMAKE_CXX_COMPILER_LAUNCHER "${G3AR_CCACHE_PROGRAM}")
  endif()
endif()
# Sanitizers (scripts/sanitize.sh): every target compiled and linked with -fsanitize=LIST, e.g.
# address,undefined; a report stops the program (no recovery), so a test that triggers one fails.
set(G3AR_SANITIZE "" CACHE STRING "Sanitizers for every target, e.g. address,undefined (scripts/sanitize.sh)")
if(G3AR_SANITIZE)
  add_compile_options(-fsanitize=${G3AR_SANITIZE} -fno-sanitize-recover=all -fno-omit-frame-pointer)
  add_link_options(-fsanitize=${G3AR_SANITIZE})
endif()
# The libFuzzer targets of tests/fuzz (scripts/fuzz.sh): Clang only. Every target gets the
# fuzzer's coverage instrumentation, so the readers' code in the stage libraries guides it.
option(G3AR_BUILD_FUZZERS "Build the libFuzzer targets of tests/fuzz (Clang; scripts/fuzz.sh)" OFF)
if(G3AR_BUILD_FUZZERS)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "G3AR_BUILD_FUZZERS needs Clang (libFuzzer), not ${CMAKE_CXX_COMPILER_ID}: "
                        "configure with -DCMAKE_CXX_COMPILER=clang++ (scripts/fuzz.sh does)")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

if(G3AR_WITH_TORCH)
  include(${PROJECT_SOURCE_DIR}/cmake/g3arTorch.cmake)
endif()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(fmt REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(Threads REQUIRED)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgcodecs imgproc features2d calib3d)
# METIS: g3ar::metis (cmake/g3arMetis.cmake; no CMake config of its own).
include(cmake/g3arMetis.cmake)
if(NOT TARGET g3ar::metis)
  message(FATAL_ERROR "METIS not found (metis.h and libmetis; Debian: libmetis-dev)")
endif()
# Bundle adjustment of the classical backbone. Ceres' config brings its own FindMETIS (whose
# METIS::METIS target is broken); g3ar links METIS through g3ar::metis only.
find_package(Ceres 2 REQUIRED)
# Georeferenced exports (UTM / EPSG CRSs, their WKT; Debian: libproj-dev, proj-data).
find_package(PROJ REQUIRED CONFIG)  # any major version from 8.1 (its config accepts its own major only)
if(PROJ_VERSION VERSION_LESS 8.1)
  message(FATAL_ERROR "PROJ ${PROJ_VERSION} found, g3ar needs 8.1 or later")
endif()
# The g3ar command line (header-only, used inside the library only).
find_package(CLI11 2 REQUIRED)

add_subdirectory(libg3ar)

if(G3AR_BUILD_PYTHON)
  add_subdirectory(bindings)
endif()
if(G3AR_BUILD_EXAMPLES)
  add_subdirectory(examples)
endif()
if(G3AR_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(G3AR_BUILD_FUZZERS)
  add_subdirectory(tests/fuzz)
endif()
