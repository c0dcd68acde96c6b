#include "g3ar/graph/proximity_graph.h"
#include "helpers.h"

namespace g3ar::bindings {

void BindGraph(py::module_& m) {
  py::enum_<EdgeKind> kind(m, "EdgeKind");
  kind.value("temporal", EdgeKind::kTemporal)
      .value("retrieval", EdgeKind::kRetrieval)
      .value("propagation", EdgeKind::kPropagation)
      .value("reconnection", EdgeKind::kReconnection);
  AcceptStringNames(kind, &EdgeKindFromName, &EdgeKindName);

  py::class_<ProximityEdge> edge(m, "ProximityEdge");
  edge.def(py::init<>())
      .def_readwrite("image_id1", &ProximityEdge::image_id1)
      .def_readwrite("image_id2", &ProximityEdge::image_id2)
      .def_readwrite("kind", &ProximityEdge::kind)
      .def_readwrite("num_inliers", &ProximityEdge::num_inliers)
      .def_readwrite("coverage", &ProximityEdge::coverage)
      .def_readwrite("weight", &ProximityEdge::weight);
  MakeDataclass(edge);

  using EdgeArray = Eigen::Matrix<uint32_t, Eigen::Dynamic, 2, Eigen::RowMajor>;
  py::class_<ProximityGraph>(m, "ProximityGraph",
                             "Verified image-proximity graph: edges weighted by w_ij = |M| max(rho_i, rho_j).")
      .def(py::init<size_t>(), py::arg("num_images") = 0)
      .def("add_edge", &ProximityGraph::AddEdge, py::arg("edge"))
      .def("add_edge",
           [](ProximityGraph& g, image_t i, image_t j, double weight, EdgeKind kind, uint32_t inliers,
              double coverage) { g.AddEdge({i, j, kind, inliers, coverage, weight}); },
           py::arg("image_id1"), py::arg("image_id2"), py::arg("weight"),
           py::arg_v("kind", EdgeKind::kRetrieval, "EdgeKind.retrieval"), py::arg("num_inliers") = 0, py::arg("coverage") = 1.0)
      .def_static("from_arrays",
                  [](size_t num_images, const EdgeArray& pairs, const Eigen::VectorXd& weights,
                     const std::optional<std::vector<EdgeKind>>& kinds,
                     const std::optional<Eigen::Matrix<uint32_t, Eigen::Dynamic, 1>>& num_inliers,
                     const std::optional<Eigen::VectorXd>& coverage) {
                    const Eigen::Index n = pairs.rows();
                    G3AR_CHECK_ARG(weights.size() == n, "{} edges but {} weights", n, weights.size());
                    G3AR_CHECK_ARG(!kinds || static_cast<Eigen::Index>(kinds->size()) == n,
                                   "{} edges but {} kinds", n, kinds ? kinds->size() : 0);
                    G3AR_CHECK_ARG(!num_inliers || num_inliers->size() == n, "{} edges but {} inlier counts", n,
                                   num_inliers ? num_inliers->size() : 0);
                    G3AR_CHECK_ARG(!coverage || coverage->size() == n, "{} edges but {} coverages", n,
                                   coverage ? coverage->size() : 0);
                    ProximityGraph graph(num_images);
                    for (Eigen::Index e = 0; e < n; ++e) {
                      graph.AddEdge({pairs(e, 0), pairs(e, 1), kinds ? (*kinds)[e] : EdgeKind::kRetrieval,
                                     num_inliers ? (*num_inliers)[e] : 0u, coverage ? (*coverage)[e] : 1.0,
                                     weights[e]});
                    }
                    return graph;
                  },
                  py::arg("num_images"), py::arg("pairs"), py::arg("weights"), py::arg("kinds") = py::none(),
                  py::arg("num_inliers") = py::none(), py::arg("coverage") = py::none(),
                  "A graph from (E, 2) image pairs and (E,) weights (optional kinds, inliers, coverage).")
      .def_property_readonly("num_images", &ProximityGraph::NumImages)
      .def_property_readonly("num_edges", &ProximityGraph::NumEdges)
      .def_property_readonly("edges", &ProximityGraph::edges)
      .def_property_readonly("pairs",
                             [](const ProximityGraph& g) {
                               EdgeArray pairs(g.NumEdges(), 2);
                               for (size_t e = 0; e < g.NumEdges(); ++e) {
                                 pairs.row(e) << g.edges()[e].image_id1, g.edges()[e].image_id2;
                               }
                               return pairs;
                             },
                             "(E, 2) image ids, smaller first")
      .def_property_readonly("weights",
                             [](const ProximityGraph& g) {
                               Eigen::VectorXd w(g.NumEdges());
                               for (size_t e = 0; e < g.NumEdges(); ++e) w[e] = g.edges()[e].weight;
                               return w;
                             })
      .def_property_readonly("kinds",
                             [](const ProximityGraph& g) {
                               std::vector<EdgeKind> kinds;
                               for (const ProximityEdge& e : g.edges()) kinds.push_back(e.kind);
                               return kinds;
                             })
      .def("incident_edges", &ProximityGraph::IncidentEdges, py::arg("image_id"))
      .def("find_edge", &ProximityGraph::FindEdge, py::arg("image_id1"), py::arg("image_id2"))
      .def("weight", &ProximityGraph::Weight, py::arg("image_id1"), py::arg("image_id2"))
      .def("count_by_kind",
           [](const ProximityGraph& g) {
             py::dict counts;
             const auto values = g.CountByKind();
             for (int k = 0; k < kNumEdgeKinds; ++k) counts[EdgeKindName(static_cast<EdgeKind>(k))] = values[k];
             return counts;
           })
      .def("components", &ProximityGraph::Components)
      .def("component_labels", &ProximityGraph::ComponentLabels)
      .def("save", &ProximityGraph::Save, py::arg("path"))
      .def_static("load", &ProximityGraph::Load, py::arg("path"))
      .def("__repr__", [](const ProximityGraph& g) {
        return "ProximityGraph(num_images=" + std::to_string(g.NumImages()) +
               ", num_edges=" + std::to_string(g.NumEdges()) + ")";
      });
}

}  // namespace g3ar::bindings
