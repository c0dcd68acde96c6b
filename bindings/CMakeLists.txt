# The pybind11 module g3ar._core: one Bind<Stage>() per stage, gathered in module.cc.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module)
if(NOT pybind11_DIR)
  execute_process(COMMAND ${Python3_EXECUTABLE} -m pybind11 --cmakedir
                  OUTPUT_VARIABLE pybind11_DIR OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
endif()
find_package(pybind11 2.10 CONFIG REQUIRED)

pybind11_add_module(_core
  module.cc core.cc features.cc backbone.cc graph.cc chunking.cc refine.cc merge.cc io.cc eval.cc synth.cc pipeline.cc graph_executor.cc)
target_link_libraries(_core PRIVATE g3ar::g3ar)

# The options' field docstrings: the comments of the public headers' data members, collected into
# generated/field_docs.h (rewritten only when the docs change) for MakeDataclass (helpers.h).
file(GLOB_RECURSE g3ar_public_headers CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/libg3ar/include/g3ar/*.h)
set(field_docs_dir ${CMAKE_CURRENT_BINARY_DIR}/generated)
add_custom_command(
  OUTPUT ${field_docs_dir}/field_docs.h
  COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/field_docs.py ${field_docs_dir}/field_docs.h
          ${PROJECT_SOURCE_DIR}/libg3ar/include/g3ar
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/field_docs.py ${g3ar_public_headers}
  COMMENT "Collecting field docstrings from libg3ar's headers"
  VERBATIM)
target_sources(_core PRIVATE ${field_docs_dir}/field_docs.h)
target_include_directories(_core PRIVATE ${field_docs_dir})
install(TARGETS _core LIBRARY DESTINATION g3ar COMPONENT python)

# Type stubs (_core.pyi) generated from the built module with pybind11-stubgen, shipped with
# py.typed so editors and type checkers see the API.
# The folder holding pybind11_stubgen is passed on explicitly: pip's isolated build environment
# is on PYTHONPATH only while CMake configures.
execute_process(
  COMMAND ${Python3_EXECUTABLE} -c
          "import os, pybind11_stubgen; print(os.path.dirname(os.path.dirname(pybind11_stubgen.__file__)))"
  RESULT_VARIABLE stubgen_missing OUTPUT_VARIABLE stubgen_path OUTPUT_STRIP_TRAILING_WHITESPACE
  ERROR_QUIET)
if(stubgen_missing)
  message(WARNING "pybind11-stubgen not found for ${Python3_EXECUTABLE}: no type stubs")
else()
  set(stub_dir ${CMAKE_CURRENT_BINARY_DIR}/stubs)
  add_custom_command(TARGET _core POST_BUILD
    COMMAND ${CMAKE_COMMAND} -E rm -rf ${stub_dir}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${stub_dir}/import/g3ar
    COMMAND ${CMAKE_COMMAND} -E copy $<TARGET_FILE:_core> ${stub_dir}/import/g3ar/
    COMMAND ${CMAKE_COMMAND} -E touch ${stub_dir}/import/g3ar/__init__.py
    COMMAND ${CMAKE_COMMAND} -E env "PYTHONPATH=${stub_dir}/import:${stubgen_path}"
            ${Python3_EXECUTABLE} -m pybind11_stubgen g3ar._core -o ${stub_dir}/out --exit-code
    COMMENT "Generating type stubs for g3ar._core"
    VERBATIM)
  install(FILES ${stub_dir}/out/g3ar/_core.pyi DESTINATION g3ar COMPONENT python)
endif()
