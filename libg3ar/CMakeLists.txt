# One library, g3ar::g3ar; each stage (one folder under include/g3ar/ and src/) adds its sources.
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

add_library(g3ar)
add_library(g3ar::g3ar ALIAS g3ar)

set(G3AR_STAGES core features retrieval backbone graph chunking merge io eval synth)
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
          ${G3AR_METIS_LIBRARY})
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

# The g3ar command.
add_executable(g3ar_cli src/exe/g3ar.cc)
target_link_libraries(g3ar_cli PRIVATE g3ar::g3ar)
set_target_properties(g3ar_cli PROPERTIES OUTPUT_NAME g3ar RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bin)
install(TARGETS g3ar_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT devel)
