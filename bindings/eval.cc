#include "g3ar/eval/metrics.h"
#include "helpers.h"

namespace g3ar::bindings {

void BindEval(py::module_& m) {
  py::class_<TrajectoryError>(m, "TrajectoryError")
      .def_readonly("num_cameras", &TrajectoryError::num_cameras)
      .def_readonly("rmse", &TrajectoryError::rmse)
      .def_readonly("mean", &TrajectoryError::mean)
      .def_readonly("median", &TrajectoryError::median)
      .def_readonly("max", &TrajectoryError::max)
      .def_readonly("reference_from_estimate", &TrajectoryError::reference_from_estimate);
  m.def("compute_ate", &ComputeAte, py::arg("estimated"), py::arg("reference"),
        "ATE of (N, 3) camera centres after a least-squares Sim(3) alignment onto the reference.");

  py::class_<PoseEvaluation> pose(m, "PoseEvaluation");
  pose.def(py::init<>())
      .def_readwrite("num_reference", &PoseEvaluation::num_reference)
      .def_readwrite("num_registered", &PoseEvaluation::num_registered)
      .def_readwrite("coverage", &PoseEvaluation::coverage)
      .def_readwrite("num_components", &PoseEvaluation::num_components)
      .def_readwrite("ate_rmse", &PoseEvaluation::ate_rmse)
      .def_readwrite("ate_mean", &PoseEvaluation::ate_mean)
      .def_readwrite("ate_median", &PoseEvaluation::ate_median)
      .def_readwrite("ate_max", &PoseEvaluation::ate_max)
      .def_readwrite("rotation_error_mean_deg", &PoseEvaluation::rotation_error_mean_deg)
      .def_readwrite("rotation_error_median_deg", &PoseEvaluation::rotation_error_median_deg)
      .def_readwrite("rotation_error_max_deg", &PoseEvaluation::rotation_error_max_deg)
      .def_readwrite("component_alignments", &PoseEvaluation::component_alignments);
  MakeDataclass(pose);
  m.def("evaluate_poses", &EvaluatePoses, py::arg("estimate"), py::arg("reference"),
        "Coverage, ATE and rotation error of a reconstruction against reference cam_from_world poses.");

  py::class_<ChamferDistance> chamfer(m, "ChamferDistance");
  chamfer.def(py::init<>())
      .def_readwrite("accuracy", &ChamferDistance::accuracy)
      .def_readwrite("completeness", &ChamferDistance::completeness)
      .def_readwrite("accuracy_median", &ChamferDistance::accuracy_median)
      .def_readwrite("beyond_2m", &ChamferDistance::beyond_2m)
      .def_readwrite("beyond_5m", &ChamferDistance::beyond_5m)
      .def_readwrite("chamfer_l1", &ChamferDistance::chamfer_l1)
      .def_readwrite("num_estimated", &ChamferDistance::num_estimated)
      .def_readwrite("num_reference", &ChamferDistance::num_reference);
  MakeDataclass(chamfer);
  m.def("compute_chamfer_l1", &ComputeChamferL1, py::arg("estimated"), py::arg("reference"),
        py::arg("num_threads") = -1, py::arg("max_queries") = 0, py::call_guard<py::gil_scoped_release>());
  m.def("pose_evaluation_to_json", &PoseEvaluationToJson, py::arg("evaluation"),
        py::arg("chamfer") = std::optional<ChamferDistance>());
  m.def("write_evaluation_json", &WriteEvaluationJson, py::arg("path"), py::arg("evaluation"),
        py::arg("chamfer") = std::optional<ChamferDistance>());
}

}  // namespace g3ar::bindings
