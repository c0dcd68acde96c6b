#include "g3ar/estimators/sim3_solver.h"
#include "g3ar/merge/chunk_assembler.h"
#include "g3ar/merge/chunk_graph.h"
#include "g3ar/merge/georeference.h"
#include "helpers.h"

namespace g3ar::bindings {
namespace {

void BindSolver(py::module_& m) {
  py::enum_<RobustKernel> kernel(m, "RobustKernel");
  kernel.value("none", RobustKernel::kNone).value("huber", RobustKernel::kHuber).value("cauchy", RobustKernel::kCauchy);
  AcceptStringNames(kernel, &RobustKernelFromName, &RobustKernelName);

  py::class_<Sim3SolverOptions> options(m, "Sim3SolverOptions",
                                        "IRLS Sim(3) options (defaults: VGGT-Long's Huber 0.1, 20 iterations).");
  options.def(py::init<>())
      .def_readwrite("kernel", &Sim3SolverOptions::kernel)
      .def_readwrite("delta", &Sim3SolverOptions::delta, "kernel scale, target-frame units")
      .def_readwrite("max_iterations", &Sim3SolverOptions::max_iterations)
      .def_readwrite("tolerance", &Sim3SolverOptions::tolerance, "relative robust-cost change that stops IRLS")
      .def_readwrite("confidence_threshold_ratio", &Sim3SolverOptions::confidence_threshold_ratio,
                     "drop points not above ratio x median confidence")
      .def_readwrite("estimate_scale", &Sim3SolverOptions::estimate_scale)
      .def("check", &Sim3SolverOptions::Check);
  MakeDataclass(options);

  py::class_<Sim3SolverStats> stats(m, "Sim3SolverStats");
  stats.def(py::init<>())
      .def_readwrite("iterations", &Sim3SolverStats::iterations)
      .def_readwrite("converged", &Sim3SolverStats::converged)
      .def_readwrite("points_given", &Sim3SolverStats::points_given)
      .def_readwrite("points_used", &Sim3SolverStats::points_used)
      .def_readwrite("inlier_fraction", &Sim3SolverStats::inlier_fraction)
      .def_readwrite("rms_residual", &Sim3SolverStats::rms_residual)
      .def_readwrite("median_residual", &Sim3SolverStats::median_residual)
      .def_readwrite("final_cost", &Sim3SolverStats::final_cost);
  MakeDataclass(stats);

  py::class_<Sim3Result>(m, "Sim3Result")
      .def_readonly("target_from_source", &Sim3Result::target_from_source)
      .def_readonly("stats", &Sim3Result::stats)
      .def("__repr__", [](const Sim3Result& r) {
        return "Sim3Result(scale=" + std::to_string(r.target_from_source.scale) +
               ", iterations=" + std::to_string(r.stats.iterations) +
               ", inlier_fraction=" + std::to_string(r.stats.inlier_fraction) + ")";
      });

  py::class_<Sim3Solver>(m, "Sim3Solver", "Confidence-weighted Umeyama + IRLS with a robust kernel.")
      .def(py::init<const Sim3SolverOptions&>(), py::arg_v("options", Sim3SolverOptions(), "Sim3SolverOptions()"))
      .def_property_readonly("options", &Sim3Solver::options)
      .def("solve",
           [](const Sim3Solver& solver, const Eigen::Ref<const Points3d>& source,
              const Eigen::Ref<const Points3d>& target, const std::optional<Eigen::VectorXd>& weights) {
             py::gil_scoped_release release;
             return solver.Solve(source, target, weights ? *weights : Eigen::VectorXd());
           },
           py::arg("source"), py::arg("target"), py::arg("weights") = py::none(),
           "target ~ T source for (N, 3) arrays; weights are confidences (optional).")
      .def("solve_with_confidences",
           [](const Sim3Solver& solver, const Eigen::Ref<const Points3d>& source,
              const Eigen::Ref<const Points3d>& target, const Eigen::VectorXd& source_confidence,
              const Eigen::VectorXd& target_confidence) {
             py::gil_scoped_release release;
             return solver.SolveWithConfidences(source, target, source_confidence, target_confidence);
           },
           py::arg("source"), py::arg("target"), py::arg("source_confidence"), py::arg("target_confidence"));
  m.def("solve_sim3_closed_form",
        [](const Eigen::Ref<const Points3d>& source, const Eigen::Ref<const Points3d>& target,
           const std::optional<Eigen::VectorXd>& weights, bool estimate_scale) {
          return SolveSim3ClosedForm(source, target, weights ? *weights : Eigen::VectorXd(), estimate_scale);
        },
        py::arg("source"), py::arg("target"), py::arg("weights") = py::none(), py::arg("estimate_scale") = true,
        "Weighted Umeyama; raises ValueError on degenerate input.");
}

void BindChunkGraph(py::module_& m) {
  py::class_<ChunkGraphEdge> edge(m, "ChunkGraphEdge");
  edge.def(py::init<>())
      .def_readwrite("chunk_index1", &ChunkGraphEdge::chunk_index1)
      .def_readwrite("chunk_index2", &ChunkGraphEdge::chunk_index2)
      .def_readwrite("shared_images", &ChunkGraphEdge::shared_images)
      .def_readwrite("max_cross_weight", &ChunkGraphEdge::max_cross_weight)
      .def_readwrite("eta", &ChunkGraphEdge::eta);
  MakeDataclass(edge);

  py::class_<ChunkGraph>(m, "ChunkGraph", "Chunks adjacent when they share images; eta = |O_kl| max w_ij.")
      .def(py::init<const std::vector<Chunk>&, const ProximityGraph&>(), py::arg("chunks"), py::arg("graph"))
      .def_property_readonly("num_chunks", &ChunkGraph::NumChunks)
      .def_property_readonly("chunk_ids", &ChunkGraph::chunk_ids)
      .def_property_readonly("edges", &ChunkGraph::edges)
      .def_property_readonly("temporal_positions", &ChunkGraph::temporal_positions)
      .def("incident_edges", &ChunkGraph::IncidentEdges, py::arg("chunk_index"))
      .def("find_edge", &ChunkGraph::FindEdge, py::arg("chunk_index1"), py::arg("chunk_index2"))
      .def("__repr__", [](const ChunkGraph& g) {
        return "ChunkGraph(num_chunks=" + std::to_string(g.NumChunks()) +
               ", num_edges=" + std::to_string(g.edges().size()) + ")";
      });

  py::enum_<AlignmentTopology> topology(m, "AlignmentTopology");
  topology.value("mst", AlignmentTopology::kMaximumSpanningTree)
      .value("temporal_chain", AlignmentTopology::kTemporalChain)
      .value("similarity_path", AlignmentTopology::kSimilarityPath)
      .value("chunk_chain", AlignmentTopology::kChunkOrderChain);
  AcceptStringNames(topology, &AlignmentTopologyFromName, &AlignmentTopologyName);

  py::class_<AlignmentForest>(m, "AlignmentForest", "Rooted spanning forest: which alignments, in which order.")
      .def_readonly("parent", &AlignmentForest::parent)
      .def_readonly("parent_edge", &AlignmentForest::parent_edge)
      .def_readonly("depth", &AlignmentForest::depth)
      .def_readonly("component", &AlignmentForest::component)
      .def_readonly("roots", &AlignmentForest::roots)
      .def_readonly("order", &AlignmentForest::order)
      .def_property_readonly("num_trees", &AlignmentForest::NumTrees)
      .def_property_readonly("max_depth", &AlignmentForest::MaxDepth)
      .def("tree_edges", &AlignmentForest::TreeEdges);
  m.def("build_alignment_forest", &BuildAlignmentForest, py::arg("graph"),
        py::arg_v("topology", AlignmentTopology::kMaximumSpanningTree, "AlignmentTopology.mst"));
  m.def("root_forest_at_centers", &RootForestAtCenters, py::arg("graph"), py::arg("edges"));
}

void BindAssembler(py::module_& m) {
  py::class_<PoseGraphOptions> pose_graph(m, "PoseGraphOptions",
                                          "Optional Sim(3) pose-graph refinement over all adjacent chunk pairs.");
  pose_graph.def(py::init<>())
      .def_readwrite("enabled", &PoseGraphOptions::enabled)
      .def_readwrite("max_iterations", &PoseGraphOptions::max_iterations)
      .def_readwrite("huber", &PoseGraphOptions::huber)
      .def_readwrite("rotation_weight", &PoseGraphOptions::rotation_weight)
      .def_readwrite("translation_weight", &PoseGraphOptions::translation_weight)
      .def_readwrite("scale_weight", &PoseGraphOptions::scale_weight)
      .def("check", &PoseGraphOptions::Check);
  MakeDataclass(pose_graph);
  py::class_<PoseGraphSummary>(m, "PoseGraphSummary")
      .def_readonly("nodes", &PoseGraphSummary::nodes)
      .def_readonly("fixed_nodes", &PoseGraphSummary::fixed_nodes)
      .def_readonly("edges", &PoseGraphSummary::edges)
      .def_readonly("iterations", &PoseGraphSummary::iterations)
      .def_readonly("initial_cost", &PoseGraphSummary::initial_cost)
      .def_readonly("final_cost", &PoseGraphSummary::final_cost)
      .def_readonly("converged", &PoseGraphSummary::converged);
  py::class_<PoseGraphEdge> pose_edge(m, "PoseGraphEdge");
  pose_edge.def(py::init<>())
      .def_readwrite("parent", &PoseGraphEdge::parent)
      .def_readwrite("child", &PoseGraphEdge::child)
      .def_readwrite("parent_from_child", &PoseGraphEdge::parent_from_child)
      .def_readwrite("child_extent", &PoseGraphEdge::child_extent)
      .def_readwrite("weight", &PoseGraphEdge::weight);
  MakeDataclass(pose_edge);
  m.def(
      "refine_pose_graph",
      [](const std::vector<PoseGraphEdge>& edges, const std::vector<uint8_t>& fixed, std::vector<Sim3d> poses,
         const PoseGraphOptions& options) {
        const PoseGraphSummary summary = RefinePoseGraph(edges, fixed, &poses, options);
        return std::make_pair(poses, summary);
      },
      py::arg("edges"), py::arg("fixed"), py::arg("world_from_node"),
      py::arg_v("options", PoseGraphOptions(), "PoseGraphOptions()"),
      "Levenberg-Marquardt over a Sim(3) pose graph; returns (refined poses, summary).");

  py::class_<ChunkAssemblerOptions> options(m, "ChunkAssemblerOptions");
  options.def(py::init<>())
      .def_readwrite("sim3", &ChunkAssemblerOptions::sim3)
      .def_readwrite("pixel_stride", &ChunkAssemblerOptions::pixel_stride)
      .def_readwrite("min_correspondences", &ChunkAssemblerOptions::min_correspondences)
      .def_readwrite("max_relative_residual", &ChunkAssemblerOptions::max_relative_residual)
      .def_readwrite("merge_points", &ChunkAssemblerOptions::merge_points)
      .def_readwrite("point_stride", &ChunkAssemblerOptions::point_stride)
      .def_readwrite("min_point_confidence", &ChunkAssemblerOptions::min_point_confidence)
      .def_readwrite("max_alternative_edges", &ChunkAssemblerOptions::max_alternative_edges)
      .def_readwrite("num_threads", &ChunkAssemblerOptions::num_threads)
      .def_readwrite("pose_graph", &ChunkAssemblerOptions::pose_graph)
      .def("check", &ChunkAssemblerOptions::Check);
  MakeDataclass(options);

  py::enum_<AlignmentStatus> status(m, "AlignmentStatus");
  status.value("aligned", AlignmentStatus::kAligned)
      .value("missing_prediction", AlignmentStatus::kMissingPrediction)
      .value("too_few_points", AlignmentStatus::kTooFewPoints)
      .value("solver_failed", AlignmentStatus::kSolverFailed)
      .value("high_residual", AlignmentStatus::kHighResidual);

  py::class_<EdgeAlignment> alignment(m, "EdgeAlignment");
  alignment.def(py::init<>())
      .def_readwrite("parent_chunk", &EdgeAlignment::parent_chunk)
      .def_readwrite("child_chunk", &EdgeAlignment::child_chunk)
      .def_readwrite("graph_edge", &EdgeAlignment::graph_edge)
      .def_readwrite("shared_images", &EdgeAlignment::shared_images)
      .def_readwrite("correspondences", &EdgeAlignment::correspondences)
      .def_readwrite("parent_from_child", &EdgeAlignment::parent_from_child)
      .def_readwrite("stats", &EdgeAlignment::stats)
      .def_readwrite("relative_residual", &EdgeAlignment::relative_residual)
      .def_readwrite("status", &EdgeAlignment::status)
      .def_readwrite("message", &EdgeAlignment::message)
      .def_property_readonly("ok", &EdgeAlignment::ok);
  MakeDataclass(alignment);

  py::class_<AssemblyResult>(m, "AssemblyResult")
      .def_readonly("reconstruction", &AssemblyResult::reconstruction)
      .def_readonly("alignments", &AssemblyResult::alignments)
      .def_readonly("world_from_chunk", &AssemblyResult::world_from_chunk)
      .def_readonly("chunk_component", &AssemblyResult::chunk_component)
      .def_readonly("missing_chunks", &AssemblyResult::missing_chunks)
      .def_readonly("rejected_predictions", &AssemblyResult::rejected_predictions)
      .def_readonly("unplaced_images", &AssemblyResult::unplaced_images)
      .def_readonly("images_from_fallback_chunk", &AssemblyResult::images_from_fallback_chunk)
      .def_readonly("loop_alignments", &AssemblyResult::loop_alignments)
      .def_readonly("pose_graph", &AssemblyResult::pose_graph)
      .def_property_readonly("num_failed_alignments", &AssemblyResult::NumFailedAlignments)
      .def("__repr__", [](const AssemblyResult& r) {
        return "AssemblyResult(images=" + std::to_string(r.reconstruction.NumImages()) +
               ", components=" + std::to_string(r.reconstruction.components.size()) +
               ", failed_alignments=" + std::to_string(r.NumFailedAlignments()) +
               ", missing_chunks=" + std::to_string(r.missing_chunks.size()) + ")";
      });

  py::class_<ChunkCorrespondences>(m, "ChunkCorrespondences")
      .def_readonly("child_points", &ChunkCorrespondences::child_points)
      .def_readonly("parent_points", &ChunkCorrespondences::parent_points)
      .def_readonly("child_confidence", &ChunkCorrespondences::child_confidence)
      .def_readonly("parent_confidence", &ChunkCorrespondences::parent_confidence);

  py::class_<ChunkAssembler>(m, "ChunkAssembler",
                             "Aligns chunks along a forest and assembles one Reconstruction.")
      .def(py::init<const ChunkAssemblerOptions&>(), py::arg_v("options", ChunkAssemblerOptions(), "ChunkAssemblerOptions()"))
      .def_property_readonly("options", &ChunkAssembler::options)
      .def("assemble", &ChunkAssembler::Assemble, py::arg("chunks"), py::arg("graph"), py::arg("forest"),
           py::arg("predictions"), py::call_guard<py::gil_scoped_release>())
      .def("align_edges", &ChunkAssembler::AlignEdges, py::arg("graph"), py::arg("forest"),
           py::arg("predictions"), py::call_guard<py::gil_scoped_release>())
      .def("compose", &ChunkAssembler::Compose, py::arg("chunks"), py::arg("graph"), py::arg("forest"),
           py::arg("predictions"), py::arg("alignments"), py::arg("loop_alignments") = std::vector<EdgeAlignment>(),
           py::call_guard<py::gil_scoped_release>())
      .def("align_loop_edges", &ChunkAssembler::AlignLoopEdges, py::arg("graph"), py::arg("forest"),
           py::arg("predictions"), py::call_guard<py::gil_scoped_release>())
      .def_static("loop_edges", &ChunkAssembler::LoopEdges, py::arg("graph"), py::arg("forest"))
      .def("find_correspondences", &ChunkAssembler::FindCorrespondences, py::arg("child"), py::arg("parent"),
           py::arg("shared_images"))
      .def("align_pair", &ChunkAssembler::AlignPair, py::arg("child"), py::arg("parent"),
           py::arg("shared_images"));
}

void BindGeoreference(py::module_& m) {
  py::class_<GeoreferenceOptions> geo_options(m, "GeoreferenceOptions");
  geo_options.def(py::init<>())
      .def_readwrite("huber_m", &GeoreferenceOptions::huber_m)
      .def_readwrite("min_images", &GeoreferenceOptions::min_images)
      .def_readwrite("min_cross_spread_m", &GeoreferenceOptions::min_cross_spread_m)
      .def("check", &GeoreferenceOptions::Check);
  MakeDataclass(geo_options);
  py::class_<GeoreferenceResult>(m, "GeoreferenceResult")
      .def_readonly("component", &GeoreferenceResult::component)
      .def_readonly("origin", &GeoreferenceResult::origin)
      .def_readonly("enu_from_world", &GeoreferenceResult::enu_from_world)
      .def_readonly("num_images", &GeoreferenceResult::num_images)
      .def_readonly("mean_error_m", &GeoreferenceResult::mean_error_m)
      .def_readonly("median_error_m", &GeoreferenceResult::median_error_m)
      .def_readonly("max_error_m", &GeoreferenceResult::max_error_m);
  m.def("enu_origin_of", &EnuOriginOf, py::arg("images"));
  m.def(
      "georeference",
      [](Reconstruction& reconstruction, const ImageCollection& images, const GeoreferenceOptions& options) {
        return Georeference(&reconstruction, images, options);
      },
      py::arg("reconstruction"), py::arg("images"), py::arg_v("options", GeoreferenceOptions(), "GeoreferenceOptions()"),
      "Moves each component with enough GPS into metres of a local ENU frame (in place); returns the fits.");
}

}  // namespace

void BindMerge(py::module_& m) {
  BindSolver(m);
  BindChunkGraph(m);
  BindAssembler(m);
  BindGeoreference(m);
}

}  // namespace g3ar::bindings
