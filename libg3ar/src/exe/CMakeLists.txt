# The g3ar command.
g3ar_declare_stage(exe DEPS pipeline torch)
add_executable(g3ar_cli g3ar.cc)
target_link_libraries(g3ar_cli PRIVATE g3ar::pipeline)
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
