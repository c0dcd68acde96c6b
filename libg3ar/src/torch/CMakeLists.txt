# The TorchScript backbone, matcher and retriever and the libtorch support they share: one
# library, g3ar::g3ar_torch, so that only what uses it loads libtorch (~0.7 s per process) and
# pays its compile time.
g3ar_declare_stage(torch DEPS core features retrieval backbone)
if(G3AR_WITH_TORCH)
  add_library(g3ar_torch torch_support.cc torchscript_backbone.cc torchscript_matcher.cc torchscript_retriever.cc)
  add_library(g3ar::g3ar_torch ALIAS g3ar_torch)
  target_link_libraries(g3ar_torch PUBLIC g3ar_backbone g3ar_features g3ar_retrieval
                                   PRIVATE g3ar_torch::torch_cpu opencv_core opencv_imgcodecs opencv_imgproc
                                           ${CMAKE_DL_LIBS})
  # torch's include folder carries its own fmt, found before the system one: use it header-only
  # here (inline namespaces keep its symbols apart from the fmt the rest of g3ar links).
  target_compile_definitions(g3ar_torch PRIVATE G3AR_TORCH_LIB_DIR="${G3AR_TORCH_LIB_DIR}" FMT_HEADER_ONLY)
  # Headers of torch are third-party code: no warnings from them.
  get_target_property(torch_includes g3ar_torch::torch_cpu INTERFACE_INCLUDE_DIRECTORIES)
  target_include_directories(g3ar_torch SYSTEM PRIVATE ${torch_includes})
  # torch 2.x headers need C++20 (the rest of g3ar is C++17; the public headers are torch-free).
  set_target_properties(g3ar_torch PROPERTIES CXX_STANDARD 20 BUILD_RPATH "${G3AR_TORCH_LIB_DIR}"
                                              INSTALL_RPATH "${G3AR_TORCH_LIB_DIR}")
  if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    target_compile_options(g3ar_torch PRIVATE -Wall -Wextra)
  endif()
  g3ar_add_link_check(g3ar_torch)
  # Installed with the other libraries: g3ar::g3ar_torch for find_package(g3ar) consumers (not in
  # the umbrella g3ar::g3ar, so only a program that asks for it links libtorch). g3arConfig.cmake
  # recreates the libtorch targets it links, at the torch this build used.
  set_target_properties(g3ar_torch PROPERTIES EXPORT_NAME g3ar_torch)
  install(TARGETS g3ar_torch EXPORT g3arTargets
    ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT devel
    LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT devel)
endif()
