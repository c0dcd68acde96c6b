#include "g3ar/chunking/chunk.h"
#include "helpers.h"

namespace g3ar::bindings {

void BindChunking(py::module_& m) {
  py::class_<Chunk> chunk(m, "Chunk", "Core partition P_k and expanded members C_k of one chunk.");
  chunk.def(py::init<>())
      .def_readwrite("chunk_id", &Chunk::chunk_id)
      .def_readwrite("core_images", &Chunk::core_images)
      .def_readwrite("members", &Chunk::members)
      .def("check", &Chunk::Check);
  MakeDataclass(chunk);
  m.def("check_chunks", &CheckChunks, py::arg("chunks"));
}

}  // namespace g3ar::bindings
