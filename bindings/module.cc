// g3ar._core: the C++ library for Python. The bindings mirror the library's stages.
#include <pybind11/pybind11.h>

#include "g3ar/core/version.h"

namespace py = pybind11;

namespace g3ar::bindings {
void BindCore(py::module_& m);
void BindFeatures(py::module_& m);
void BindBackbone(py::module_& m);
void BindClassicalBackbone(py::module_& m);
void BindGraph(py::module_& m);
void BindChunking(py::module_& m);
void BindRefine(py::module_& m);
void BindMerge(py::module_& m);
void BindIo(py::module_& m);
void BindEval(py::module_& m);
void BindSynth(py::module_& m);
void BindPipeline(py::module_& m);
void BindGraphExecutor(py::module_& m);
void BindGraphTasks(py::module_& m);
}  // namespace g3ar::bindings

PYBIND11_MODULE(_core, m) {
  m.doc() = "g3ar: graph-guided neural visual geometry for aerial registration (C++ core)";
  m.attr("__version__") = g3ar::kVersion;  // CMakeLists.txt's project() version (g3ar/core/version.h)
  g3ar::bindings::BindCore(m);
  g3ar::bindings::BindGraph(m);
  g3ar::bindings::BindFeatures(m);  // features, retrieval and graph building: after the graph type
  g3ar::bindings::BindChunking(m);
  g3ar::bindings::BindBackbone(m);  // backbones and the scheduler take chunks
  g3ar::bindings::BindClassicalBackbone(m);
  g3ar::bindings::BindRefine(m);
  g3ar::bindings::BindMerge(m);
  g3ar::bindings::BindIo(m);
  g3ar::bindings::BindEval(m);
  g3ar::bindings::BindSynth(m);
  g3ar::bindings::BindGraphExecutor(m);  // the pipeline takes executors
  g3ar::bindings::BindPipeline(m);  // nests the options of every stage
  g3ar::bindings::BindGraphTasks(m);  // the graph's task functions take a Pipeline
}
