#include "g3ar/chunking/chunk.h"
#include "g3ar/chunking/chunker.h"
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

  py::class_<ChunkerOptions> options(m, "ChunkerOptions", "Budgets b_p (partition) and b_c (expanded chunk).");
  options.def(py::init<>())
      .def_readwrite("partition_budget", &ChunkerOptions::partition_budget)
      .def_readwrite("chunk_budget", &ChunkerOptions::chunk_budget)
      .def_readwrite("metis_seed", &ChunkerOptions::metis_seed)
      .def("check", &ChunkerOptions::Check);
  MakeDataclass(options);
  py::enum_<PartitionMethod>(m, "PartitionMethod")
      .value("whole_component", PartitionMethod::kWholeComponent)
      .value("metis", PartitionMethod::kMetis)
      .value("sequential", PartitionMethod::kSequential);
  py::class_<ChunkStats> stats(m, "ChunkStats");
  stats.def(py::init<>())
      .def_readwrite("component", &ChunkStats::component)
      .def_readwrite("method", &ChunkStats::method)
      .def_readwrite("internal_weight", &ChunkStats::internal_weight)
      .def_readwrite("cut_weight", &ChunkStats::cut_weight)
      .def_readwrite("expanded", &ChunkStats::expanded);
  MakeDataclass(stats);
  py::class_<ChunkPlan>(m, "ChunkPlan", "Chunks (core + members) with per-chunk statistics.")
      .def(py::init<>())
      .def_readwrite("chunks", &ChunkPlan::chunks)
      .def_readwrite("stats", &ChunkPlan::stats)
      .def_readwrite("num_images", &ChunkPlan::num_images)
      .def("check", &ChunkPlan::Check)
      .def("save", &ChunkPlan::Save, py::arg("path"))
      .def_static("load", &ChunkPlan::Load, py::arg("path"))
      .def("__len__", [](const ChunkPlan& p) { return p.chunks.size(); })
      .def("__repr__", [](const ChunkPlan& p) {
        return "ChunkPlan(chunks=" + std::to_string(p.chunks.size()) +
               ", images=" + std::to_string(p.num_images) + ")";
      });
  py::class_<Chunker>(m, "Chunker", "Weighted METIS chunking of a proximity graph, per component.")
      .def(py::init<const ChunkerOptions&>(), py::arg_v("options", ChunkerOptions(), "ChunkerOptions()"))
      .def_property_readonly("options", &Chunker::options)
      .def("plan", &Chunker::Plan, py::arg("graph"), py::call_guard<py::gil_scoped_release>());
  py::class_<SequentialChunkerOptions> sequential(m, "SequentialChunkerOptions");
  sequential.def(py::init<>())
      .def_readwrite("chunk_size", &SequentialChunkerOptions::chunk_size)
      .def_readwrite("overlap", &SequentialChunkerOptions::overlap);
  MakeDataclass(sequential);
  m.def("sequential_chunks", py::overload_cast<size_t, const SequentialChunkerOptions&>(&SequentialChunks),
        py::arg("num_images"), py::arg_v("options", SequentialChunkerOptions(), "SequentialChunkerOptions()"),
        "VGGT-Long style chunks over image order (fixed size and overlap).");
  m.def("sequential_chunks",
        py::overload_cast<const std::vector<image_t>&, const SequentialChunkerOptions&>(&SequentialChunks),
        py::arg("order"), py::arg_v("options", SequentialChunkerOptions(), "SequentialChunkerOptions()"),
        "The same windows over a given image order (a permutation of 0..n-1).");
  m.def(
      "similarity_order",
      [](const std::vector<std::vector<std::pair<image_t, double>>>& neighbours) {
        std::vector<std::vector<ScoredImage>> scored(neighbours.size());
        for (size_t i = 0; i < neighbours.size(); ++i) {
          for (const auto& [image, score] : neighbours[i]) scored[i].push_back({image, score});
        }
        return SimilarityOrder(scored);
      },
      py::arg("neighbours"),
      "MERG3R-style greedy Hamiltonian path: neighbours[i] = [(image_id, score), ...] best first.");
  py::enum_<ChunkingMethod> method(m, "ChunkingMethod");
  method.value("graph", ChunkingMethod::kGraph)
      .value("sequential", ChunkingMethod::kSequential)
      .value("similarity", ChunkingMethod::kSimilarity);
  AcceptStringNames(method, &ChunkingMethodFromName, &ChunkingMethodName);
}

}  // namespace g3ar::bindings
