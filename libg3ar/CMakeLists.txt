# libg3ar: one library per stage folder (g3ar::core, g3ar::features, ...), each built from
# src/<stage>/ with its headers in include/g3ar/<stage>/, linking only the stages it declares;
# g3ar::g3ar is all of them, for consumers.
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

# The stage order, lowest first; it is written here only. A stage declares the stages it uses
# (DEPS, each earlier in this list) and may include and link those and what they declare, never
# a later stage. Two checks hold the code to it: with G3AR_LINK_CHECKS each stage library is
# linked on its own into a shared object with --no-undefined (a call into an undeclared stage
# fails to link), and the test "layering: ..." reads every #include of libg3ar/ against the
# declarations written to g3ar_stages.txt (tests/layering/check_stage_order.py).
# torch is the TorchScript backbone, matcher and retriever (the one library that links libtorch,
# built with G3AR_WITH_TORCH); refine is the global refinement the merge ends with; exe is the g3ar
# command.
set(G3AR_STAGES core estimators features retrieval graph chunking backbone torch refine merge io eval synth pipeline exe)
option(G3AR_LINK_CHECKS "Link each stage library on its own with --no-undefined" ${G3AR_BUILD_TESTS})

set(G3AR_INCLUDE_DIR ${CMAKE_CURRENT_SOURCE_DIR}/include)
# g3ar/core/version.h, from project()'s version: the one place it is written.
set(G3AR_GENERATED_INCLUDE_DIR ${CMAKE_CURRENT_BINARY_DIR}/include)
configure_file(include/g3ar/core/version.h.in ${G3AR_GENERATED_INCLUDE_DIR}/g3ar/core/version.h @ONLY)
set(G3AR_LINK_CHECK_SOURCE ${CMAKE_CURRENT_BINARY_DIR}/link_check.cc)
file(CONFIGURE OUTPUT ${G3AR_LINK_CHECK_SOURCE} CONTENT "// Empty: the link check links a stage library alone.\n")
set_property(GLOBAL PROPERTY G3AR_STAGE_LIST "")

# g3ar_declare_stage(STAGE DEPS stage...): records a stage and the stages it uses.
function(g3ar_declare_stage stage)
  cmake_parse_arguments(PARSE_ARGV 1 arg "" "" "DEPS")
  get_property(declared GLOBAL PROPERTY G3AR_STAGE_LIST)
  foreach(dep IN LISTS arg_DEPS)
    if(NOT dep IN_LIST declared)
      message(FATAL_ERROR "stage '${stage}' uses '${dep}', which is not a stage before it in G3AR_STAGES")
    endif()
  endforeach()
  set_property(GLOBAL APPEND PROPERTY G3AR_STAGE_LIST ${stage})
  set_property(GLOBAL PROPERTY G3AR_STAGE_DEPS_${stage} "${arg_DEPS}")
endfunction()

# g3ar_add_library(STAGE SOURCES file... DEPS stage... [LIBRARIES lib...] [PRIVATE_LIBRARIES lib...]):
# the stage's library g3ar_STAGE (g3ar::STAGE), third-party LIBRARIES in its interface.
function(g3ar_add_library stage)
  cmake_parse_arguments(PARSE_ARGV 1 arg "" "" "SOURCES;DEPS;LIBRARIES;PRIVATE_LIBRARIES")
  g3ar_declare_stage(${stage} DEPS ${arg_DEPS})
  set(target g3ar_${stage})
  add_library(${target} ${arg_SOURCES})
  add_library(g3ar::${stage} ALIAS ${target})
  set_target_properties(${target} PROPERTIES EXPORT_NAME ${stage} VERSION ${PROJECT_VERSION}
                                             SOVERSION ${PROJECT_VERSION_MAJOR})
  target_include_directories(${target} PUBLIC $<BUILD_INTERFACE:${G3AR_INCLUDE_DIR}>
                                              $<BUILD_INTERFACE:${G3AR_GENERATED_INCLUDE_DIR}>
                                              $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
  list(TRANSFORM arg_DEPS PREPEND g3ar_ OUTPUT_VARIABLE stage_targets)
  target_link_libraries(${target} PUBLIC ${stage_targets} Eigen3::Eigen fmt::fmt Threads::Threads ${arg_LIBRARIES}
                                  PRIVATE ${arg_PRIVATE_LIBRARIES})
  target_compile_features(${target} PUBLIC cxx_std_17)
  if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic)
  endif()
  set_property(GLOBAL APPEND PROPERTY G3AR_STAGE_TARGETS ${target})
  g3ar_add_link_check(${target})
endfunction()

# With G3AR_LINK_CHECKS, TARGET_link_check: TARGET linked alone into a shared object with
# --no-undefined, so a call into a library TARGET does not link fails the build.
function(g3ar_add_link_check target)
  if(NOT G3AR_LINK_CHECKS)
    return()
  endif()
  add_library(${target}_link_check SHARED ${G3AR_LINK_CHECK_SOURCE})
  get_target_property(type ${target} TYPE)
  if(type STREQUAL "STATIC_LIBRARY")
    target_link_libraries(${target}_link_check PRIVATE "$<LINK_LIBRARY:WHOLE_ARCHIVE,${target}>")
  else()
    target_link_libraries(${target}_link_check PRIVATE ${target})
  endif()
  target_link_options(${target}_link_check PRIVATE LINKER:--no-undefined)
endfunction()

foreach(stage IN LISTS G3AR_STAGES)
  add_subdirectory(src/${stage})
endforeach()

# What the layering test reads: one line per stage, "stage: used stages".
set(stage_lines "")
get_property(declared GLOBAL PROPERTY G3AR_STAGE_LIST)
foreach(stage IN LISTS declared)
  get_property(deps GLOBAL PROPERTY G3AR_STAGE_DEPS_${stage})
  list(JOIN deps " " deps)
  string(APPEND stage_lines "${stage}: ${deps}\n")
endforeach()
file(CONFIGURE OUTPUT ${PROJECT_BINARY_DIR}/g3ar_stages.txt CONTENT "${stage_lines}")

# The umbrella target of consumers: every stage.
get_property(stage_targets GLOBAL PROPERTY G3AR_STAGE_TARGETS)
add_library(g3ar INTERFACE)
add_library(g3ar::g3ar ALIAS g3ar)
target_link_libraries(g3ar INTERFACE ${stage_targets})

# Installation: headers, libraries, and a relocatable g3arConfig.cmake for find_package(g3ar).
install(DIRECTORY include/g3ar DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} COMPONENT devel PATTERN "*.in" EXCLUDE)
install(FILES ${G3AR_GENERATED_INCLUDE_DIR}/g3ar/core/version.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/g3ar/core
        COMPONENT devel)
install(TARGETS g3ar ${stage_targets} EXPORT g3arTargets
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
              ${PROJECT_SOURCE_DIR}/cmake/g3arMetis.cmake
        DESTINATION ${G3AR_CMAKE_DIR} COMPONENT devel)
