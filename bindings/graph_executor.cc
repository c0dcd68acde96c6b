// The graph stage's executors (g3ar/graph/graph_executor.h, graph_shards.h): a Python subclass of
// GraphExecutor (g3ar.distributed.RayGraphExecutor) runs the stage's tasks elsewhere, and the task
// functions a worker calls on its copy of the workspace.
#include <fmt/format.h>
#include <pybind11/eigen.h>
#include <pybind11/stl.h>

#include "g3ar/graph/graph_builder.h"
#include "g3ar/graph/graph_executor.h"
#include "g3ar/graph/graph_shards.h"
#include "g3ar/pipeline/pipeline.h"
#include "helpers.h"

namespace g3ar::bindings {
namespace {

class PyGraphExecutor : public GraphExecutor {
 public:
  void ExtractFeatures(const GraphTasks& tasks) override {
    PYBIND11_OVERRIDE_PURE_NAME(void, GraphExecutor, "extract_features", ExtractFeatures, tasks);
  }
  std::vector<std::vector<ScoredImage>> Retrieve(const GraphTasks& tasks, const Retriever& retriever, int top_k,
                                                 int exclude_temporal_window) override {
    {
      py::gil_scoped_acquire gil;
      const py::function override = py::get_override(static_cast<const GraphExecutor*>(this), "retrieve");
      if (override) {
        return override(&tasks, &retriever, top_k, exclude_temporal_window)
            .cast<std::vector<std::vector<ScoredImage>>>();
      }
    }
    return GraphExecutor::Retrieve(tasks, retriever, top_k, exclude_temporal_window);
  }
  std::vector<VerificationResult> Verify(const GraphTasks& tasks, size_t round, const std::vector<CandidatePair>& pairs,
                                         const std::string& label) override {
    PYBIND11_OVERRIDE_PURE_NAME(std::vector<VerificationResult>, GraphExecutor, "verify", Verify, tasks, round, pairs,
                                label);
  }
};

// Pairs as (image_id1, image_id2, kind) tuples, the form they cross to workers in.
using PairTuple = std::tuple<image_t, image_t, int>;

std::vector<CandidatePair> PairsFromTuples(const std::vector<PairTuple>& tuples) {
  std::vector<CandidatePair> pairs;
  pairs.reserve(tuples.size());
  for (const auto& [a, b, kind] : tuples) {
    G3AR_CHECK_ARG(kind >= 0 && kind < kNumEdgeKinds, "pair ({}, {}): bad edge kind {}", a, b, kind);
    pairs.push_back({a, b, static_cast<EdgeKind>(kind)});
  }
  return pairs;
}

}  // namespace

void BindGraphExecutor(py::module_& m) {
  py::class_<CandidatePair>(m, "CandidatePair")
      .def(py::init<>())
      .def(py::init([](image_t a, image_t b, EdgeKind kind) { return CandidatePair{a, b, kind}; }), py::arg("image_id1"),
           py::arg("image_id2"), py::arg_v("kind", EdgeKind::kTemporal, "EdgeKind.temporal"))
      .def_readwrite("image_id1", &CandidatePair::image_id1)
      .def_readwrite("image_id2", &CandidatePair::image_id2)
      .def_readwrite("kind", &CandidatePair::kind)
      .def("as_tuple", [](const CandidatePair& p) { return PairTuple(p.image_id1, p.image_id2, static_cast<int>(p.kind)); })
      .def("__repr__", [](const CandidatePair& p) {
        return fmt::format("CandidatePair({}, {}, {})", p.image_id1, p.image_id2, EdgeKindName(p.kind));
      });
  py::class_<VerificationResult>(m, "VerificationResult", "One verified pair (graph/verification.h).")
      .def(py::init<>())
      .def_readonly("num_matches", &VerificationResult::num_matches)
      .def_readonly("num_inliers", &VerificationResult::num_inliers)
      .def_readonly("coverage1", &VerificationResult::coverage1)
      .def_readonly("coverage2", &VerificationResult::coverage2)
      .def_readonly("weight", &VerificationResult::weight)
      .def_readonly("verified", &VerificationResult::verified)
      .def_readonly("guided", &VerificationResult::guided)
      .def_readonly("H", &VerificationResult::H, "normalised-coordinate homography, first to second (zero: none)")
      .def_readonly("F", &VerificationResult::F)
      .def_readonly("inliers", &VerificationResult::inliers);
  py::class_<GraphTasks>(m, "GraphTasks", "What a graph task needs: the images, the feature store, the matcher.")
      .def_property_readonly("images", [](const GraphTasks& t) { return t.images; }, py::return_value_policy::reference)
      .def_readonly("num_threads", &GraphTasks::num_threads)
      .def_readonly("feature_memory_mb", &GraphTasks::feature_memory_mb);
  py::class_<GraphExecutor, PyGraphExecutor>(
      m, "GraphExecutor",
      "Where the graph stage's tasks run. Subclass it and implement extract_features(tasks) and "
      "verify(tasks, round, pairs, label) -> list[VerificationResult] (retrieve(tasks, retriever, k, window) "
      "optional); give it to Pipeline.use_graph_executor. Any executor gives the local graph.")
      .def(py::init<>())
      .def("extract_features", &GraphExecutor::ExtractFeatures, py::arg("tasks"))
      .def("retrieve", &GraphExecutor::Retrieve, py::arg("tasks"), py::arg("retriever"), py::arg("top_k"),
           py::arg("exclude_temporal_window"))
      .def("verify", &GraphExecutor::Verify, py::arg("tasks"), py::arg("round"), py::arg("pairs"), py::arg("label"));
  py::class_<LocalGraphExecutor, GraphExecutor>(m, "LocalGraphExecutor", "This process's threads (the default).")
      .def(py::init<>());
  py::class_<GraphShard>(m, "GraphShard")
      .def(py::init([](int index, int count) { return GraphShard{index, count}; }), py::arg("index"), py::arg("count"))
      .def_readonly("index", &GraphShard::index)
      .def_readonly("count", &GraphShard::count);
  m.def("build_proximity_graph", &BuildProximityGraph, py::arg("images"), py::arg("store"), py::arg("matcher"),
        py::arg("retriever") = nullptr, py::arg_v("options", GraphBuilderOptions(), "GraphBuilderOptions()"),
        py::arg("executor") = nullptr, py::call_guard<py::gil_scoped_release>(),
        "executor: a GraphExecutor (default: this process's threads); every executor gives the same graph.");
  m.def("parse_graph_shard", &ParseGraphShard, py::arg("text"), "'I/N' -> GraphShard");
  py::register_exception<GraphShardDone>(m, "GraphShardDone", PyExc_RuntimeError);
  py::register_exception<GraphShardsPending>(m, "GraphShardsPending", PyExc_RuntimeError);
}

// Task functions for workers, on a Pipeline.open(workspace) of their own: after Pipeline's binding.
void BindGraphTasks(py::module_& m) {
  m.def(
      "extract_image_features",
      [](Pipeline& pipeline, const std::vector<image_t>& image_ids) {
        py::gil_scoped_release release;
        ExtractImageFeatures(pipeline.TasksForGraph(), image_ids);
      },
      py::arg("pipeline"), py::arg("image_ids"), "Extracts (or finds stored) these images' features in the workspace.");
  m.def(
      "verify_pairs_encoded",
      [](Pipeline& pipeline, const std::vector<PairTuple>& tuples) {
        const std::vector<CandidatePair> pairs = PairsFromTuples(tuples);
        std::string bytes;
        {
          py::gil_scoped_release release;
          bytes = EncodeVerifications(pairs, VerifyPairs(pipeline.TasksForGraph(), pairs, "verify (task)"));
        }
        return py::bytes(bytes);
      },
      py::arg("pipeline"), py::arg("pairs"),
      "Verifies (image_id1, image_id2, kind) pairs with the workspace's features and options; the results "
      "encoded (decode_verifications).");
  m.def(
      "decode_verifications",
      [](const py::bytes& bytes, const std::vector<CandidatePair>& pairs) {
        return DecodeVerifications(std::string(bytes), pairs, "verification task result");
      },
      py::arg("data"), py::arg("pairs"), "The VerificationResults verify_pairs_encoded returned, checked against pairs.");
}

}  // namespace g3ar::bindings
