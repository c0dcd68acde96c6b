# One library, g3ar::g3ar; each stage (one folder under include/g3ar/ and src/) adds its sources.
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

add_library(g3ar)
add_library(g3ar::g3ar ALIAS g3ar)

set(G3AR_STAGES core features retrieval backbone graph chunking merge io eval synth pipeline)
foreach(stage IN LISTS G3AR_STAGES)
  add_subdirectory(src/${stage})
endforeach()

target_include_directories(g3ar PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(g3ar
  PUBLIC Eigen3::Eigen fmt::fmt Threads::Threads
  PRIVATE nlohmann_json::nlohmann_json opencv_core opencv_imgcodecs opencv_imgproc
          opencv_features2d opencv_calib3d
          ${G3AR_METIS_LIBRARY} Ceres::ceres exiv2lib $<BUILD_INTERFACE:CLI11::CLI11>)
target_include_directories(g3ar SYSTEM PRIVATE ${G3AR_METIS_INCLUDE_DIR})
target_compile_features(g3ar PUBLIC cxx_std_17)
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(g3ar PRIVATE -Wall -Wextra -Wpedantic)
endif()
set_target_properties(g3ar PROPERTIES VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR})

# Installation: headers, library, and a relocatable g3arConfig.cmake for find_package(g3ar).
install(DIRECTORY include/g3ar DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} COMPONENT devel)
install(TARGETS g3ar EXPORT g3arTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT devel
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT devel
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT devel)
set(G3AR_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/g3ar)
install(EXPORT g3arTargets NAMESPACE g3ar:: DESTINATION ${G3AR_CMAKE_DIR} COMPONENT devel)
configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/g3arConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/g3arConfig.cmake INSTALL_DESTINATION ${G3AR_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/g3arConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/g3arConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/g3arConfigVersion.cmake
        DESTINATION ${G3AR_CMAKE_DIR} COMPONENT devel)

# The TorchScript backbone: its own library, so only what uses it loads libtorch (~0.7 s per
# process) and pays its compile time.
if(G3AR_WITH_TORCH)
  add_library(g3ar_torch
    src/backbone/torchscript/torch_support.cc
    src/backbone/torchscript/torchscript_backbone.cc
    src/features/torchscript/torchscript_matcher.cc
    src/retrieval/torchscript/torchscript_retriever.cc)
  add_library(g3ar::g3ar_torch ALIAS g3ar_torch)
  target_link_libraries(g3ar_torch PUBLIC g3ar::g3ar
                                   PRIVATE g3ar_torch::torch_cpu opencv_core opencv_imgcodecs opencv_imgproc
                                           ${CMAKE_DL_LIBS})
  # torch's include folder carries its own fmt, found before the system one: use it header-only
  # here (inline namespaces keep its symbols apart from the fmt the rest of g3ar links).
  target_compile_definitions(g3ar_torch PRIVATE G3AR_TORCH_LIB_DIR="${G3AR_TORCH_LIB_DIR}" FMT_HEADER_ONLY)
  # Headers of torch are third-party code: no warnings from them.
  get_target_property(_torch_includes g3ar_torch::torch_cpu INTERFACE_INCLUDE_DIRECTORIES)
  target_include_directories(g3ar_torch SYSTEM PRIVATE ${_torch_includes})
  # torch 2.x headers need C++20 (the rest of g3ar is C++17; the public header is torch-free).
  set_target_properties(g3ar_torch PROPERTIES CXX_STANDARD 20 BUILD_RPATH "${G3AR_TORCH_LIB_DIR}"
                                              INSTALL_RPATH "${G3AR_TORCH_LIB_DIR}")
  if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    target_compile_options(g3ar_torch PRIVATE -Wall -Wextra)
  endif()
endif()

# The g3ar command.
add_executable(g3ar_cli src/exe/g3ar.cc)
target_link_libraries(g3ar_cli PRIVATE g3ar::g3ar)
if(G3AR_WITH_TORCH)
  target_link_libraries(g3ar_cli PRIVATE g3ar::g3ar_torch)
  target_compile_definitions(g3ar_cli PRIVATE G3AR_CLI_WITH_TORCH)
endif()
# `g3ar report` draws with the Python package: default to the interpreter of the build's venv.
if(G3AR_TORCH_PYTHON)
  target_compile_definitions(g3ar_cli PRIVATE G3AR_REPORT_PYTHON="${G3AR_TORCH_PYTHON}")
endif()
set_target_properties(g3ar_cli PROPERTIES OUTPUT_NAME g3ar RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bin)
install(TARGETS g3ar_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT devel)
