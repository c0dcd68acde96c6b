# A separate project that uses an installed g3ar, as another SfM tool would.
cmake_minimum_required(VERSION 3.25)
project(g3ar_consumer LANGUAGES CXX)

find_package(g3ar 0.1 REQUIRED)

add_executable(g3ar_consumer main.cc)
target_link_libraries(g3ar_consumer PRIVATE g3ar::g3ar)
# The package's version (g3arConfigVersion.cmake) against the installed header's.
target_compile_definitions(g3ar_consumer PRIVATE G3AR_PACKAGE_VERSION="${g3ar_VERSION}")

# A g3ar built with the TorchScript backbone also exports g3ar::g3ar_torch (libtorch linked only
# by what asks for it): load a missing model file and expect g3ar's error.
if(TARGET g3ar::g3ar_torch)
  add_executable(g3ar_torch_consumer torch_main.cc)
  target_link_libraries(g3ar_torch_consumer PRIVATE g3ar::g3ar_torch)
endif()
