# The pybind11 module g3ar._core: one Bind<Stage>() per stage, gathered in module.cc.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module)
if(NOT pybind11_DIR)
  execute_process(COMMAND ${Python3_EXECUTABLE} -m pybind11 --cmakedir
                  OUTPUT_VARIABLE pybind11_DIR OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
endif()
find_package(pybind11 2.10 CONFIG REQUIRED)

pybind11_add_module(_core
  module.cc core.cc backbone.cc graph.cc chunking.cc merge.cc eval.cc synth.cc)
target_link_libraries(_core PRIVATE g3ar::g3ar)
install(TARGETS _core LIBRARY DESTINATION g3ar COMPONENT python)
