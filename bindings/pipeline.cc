#include "g3ar/chunking/rescue.h"
#include "g3ar/pipeline/command_line.h"
#include "g3ar/pipeline/pipeline.h"
#include "g3ar/pipeline/thread_limit.h"
#include "g3ar/core/threading.h"
#include "helpers.h"

#include <pybind11/functional.h>

namespace g3ar::bindings {
namespace {

// Runs `body` without the GIL and with Ctrl-C turned into a cancel request (inference stops
// after the running chunks); a cancelled call raises KeyboardInterrupt afterwards.
template <typename Result>
Result Interruptible(Pipeline& pipeline, const std::function<Result()>& body) {
  std::optional<Result> result;
  bool cancelled = false;
  {
    py::gil_scoped_release release;
    InterruptScope interrupt;
    pipeline.SetCancelFlag(interrupt.flag());
    try {
      result.emplace(body());
    } catch (...) {
      pipeline.SetCancelFlag(nullptr);
      throw;
    }
    cancelled = pipeline.Cancelled();
    pipeline.SetCancelFlag(nullptr);
  }
  if (cancelled) {
    PyErr_SetNone(PyExc_KeyboardInterrupt);
    throw py::error_already_set();
  }
  return *result;
}

}  // namespace

void BindPipeline(py::module_& m) {
  py::enum_<RetrievalMethod> retrieval_method(m, "RetrievalMethod");
  retrieval_method.value("vlad", RetrievalMethod::kVlad)
      .value("gps", RetrievalMethod::kGps)
      .value("none", RetrievalMethod::kNone);
  AcceptStringNames(retrieval_method, &RetrievalMethodFromName, &RetrievalMethodName);
  py::enum_<Stage> stage(m, "Stage", "Pipeline stages, in order.");
  stage.value("images", Stage::kImages)
      .value("graph", Stage::kGraph)
      .value("chunk", Stage::kChunks)
      .value("infer", Stage::kInfer)
      .value("merge", Stage::kMerge);
  AcceptStringNames(stage, &StageFromName, &StageName);
  py::enum_<ExportFormat> format(m, "ExportFormat");
  format.value("colmap_text", ExportFormat::kColmapText)
      .value("colmap_binary", ExportFormat::kColmapBinary)
      .value("ply", ExportFormat::kPly)
      .value("nerfstudio", ExportFormat::kNerfstudio)
      .value("las", ExportFormat::kLas);
  AcceptStringNames(format, &ExportFormatFromName, &ExportFormatName);

  py::class_<RetrievalStageOptions> retrieval(m, "RetrievalStageOptions");
  retrieval.def(py::init<>())
      .def_readwrite("method", &RetrievalStageOptions::method)
      .def_readwrite("vlad", &RetrievalStageOptions::vlad)
      .def_readwrite("gps", &RetrievalStageOptions::gps)
      .def("check", &RetrievalStageOptions::Check);
  MakeDataclass(retrieval);
  py::class_<ChunkingStageOptions, ChunkerOptions> chunking(m, "ChunkingStageOptions",
                                                           "The graph chunker's budgets, or a baseline chunking.");
  chunking.def(py::init<>())
      .def_readwrite("method", &ChunkingStageOptions::method, "graph | sequential | similarity")
      .def_readwrite("overlap", &ChunkingStageOptions::overlap)
      .def_readwrite("similarity_neighbours", &ChunkingStageOptions::similarity_neighbours)
      .def("check", &ChunkingStageOptions::Check);
  MakeDataclass(chunking);
  py::class_<BackboneStageOptions> backbone(m, "BackboneStageOptions");
  backbone.def(py::init<>())
      .def_readwrite("spec", &BackboneStageOptions::spec,
                     "classical | simulated[:FAMILY] | torchscript:FILE | python:MODULE.CLASS")
      .def_readwrite("num_workers", &BackboneStageOptions::num_workers)
      .def_readwrite("device", &BackboneStageOptions::device)
      .def_readwrite("classical", &BackboneStageOptions::classical)
      .def_readwrite("scheduler", &BackboneStageOptions::scheduler)
      .def_readwrite("simulated_seed", &BackboneStageOptions::simulated_seed)
      .def_readwrite("rescue", &BackboneStageOptions::rescue)
      .def_readwrite("rescue_anchors", &BackboneStageOptions::rescue_anchors)
      .def_readwrite("rescue_context", &BackboneStageOptions::rescue_context)
      .def_readwrite("rescue_min_component", &BackboneStageOptions::rescue_min_component)
      .def("check", &BackboneStageOptions::Check);
  MakeDataclass(backbone);
  py::class_<MergeStageOptions> merge(m, "MergeStageOptions");
  merge.def(py::init<>())
      .def_readwrite("topology", &MergeStageOptions::topology)
      .def_readwrite("assembler", &MergeStageOptions::assembler)
      .def_readwrite("max_points", &MergeStageOptions::max_points)
      .def_readwrite("georeference", &MergeStageOptions::georeference)
      .def_readwrite("georeference_options", &MergeStageOptions::georeference_options)
      .def_readwrite("refine", &MergeStageOptions::refine)
      .def("check", &MergeStageOptions::Check);
  MakeDataclass(merge);
  py::class_<PipelineOptions> options(m, "PipelineOptions",
                                      "Options of every stage; PipelineOptions.preset('fast' | 'paper' | "
                                      "'wide-retrieval') starts from a named preset.");
  options.def(py::init<>())
      .def_readwrite("preset", &PipelineOptions::preset)
      .def_readwrite("images", &PipelineOptions::images)
      .def_readwrite("matcher", &PipelineOptions::matcher)
      .def_readwrite("features", &PipelineOptions::features)
      .def_readwrite("retrieval", &PipelineOptions::retrieval)
      .def_readwrite("graph", &PipelineOptions::graph)
      .def_readwrite("chunking", &PipelineOptions::chunking)
      .def_readwrite("backbone", &PipelineOptions::backbone)
      .def_readwrite("merge", &PipelineOptions::merge)
      .def_readwrite("num_threads", &PipelineOptions::num_threads)
      .def_static("preset_options", &PipelineOptions::Preset, py::arg("name"))
      .def_static("preset_names", &PipelineOptions::PresetNames)
      .def("to_json", &PipelineOptions::ToJson, py::arg("indent") = 2)
      .def_static("from_json", py::overload_cast<const std::string&, const PipelineOptions&>(&PipelineOptions::FromJson),
                  py::arg("json"), py::arg_v("base", PipelineOptions(), "PipelineOptions()"),
                  "options from JSON; fields it omits come from base")
      .def("check", &PipelineOptions::Check);
  MakeDataclass(options);

  py::class_<StageRun>(m, "StageRun")
      .def_readonly("stage", &StageRun::stage)
      .def_readonly("reused", &StageRun::reused)
      .def_readonly("seconds", &StageRun::seconds)
      .def_readonly("recorded_seconds", &StageRun::recorded_seconds)
      .def_readonly("peak_rss_bytes", &StageRun::peak_rss_bytes)
      .def("__repr__", [](const StageRun& run) {
        return fmt::format("StageRun({}, {}, {:.2f} s)", StageName(run.stage), run.reused ? "reused" : "ran",
                           run.seconds);
      });
  py::class_<InferenceSummary>(m, "InferenceSummary")
      .def_readonly("planned", &InferenceSummary::planned)
      .def_readonly("requested", &InferenceSummary::requested)
      .def_readonly("reused", &InferenceSummary::reused)
      .def_readonly("inferred", &InferenceSummary::inferred)
      .def_readonly("failed", &InferenceSummary::failed)
      .def_readonly("cancelled", &InferenceSummary::cancelled)
      .def_readonly("missing", &InferenceSummary::missing)
      .def_readonly("records", &InferenceSummary::records)
      .def_readonly("rescue_chunks", &InferenceSummary::rescue_chunks)
      .def_readonly("rescue_images", &InferenceSummary::rescue_images)
      .def_readonly("seconds", &InferenceSummary::seconds)
      .def("__repr__", [](const InferenceSummary& s) {
        return fmt::format("InferenceSummary(inferred={}, reused={}, failed={}, missing={})", s.inferred, s.reused,
                           s.failed.size(), s.missing.size());
      });
  py::class_<MergeResult>(m, "MergeResult", "The merge stage's result: the reconstruction and what happened.")
      .def_readonly("reconstruction", &MergeResult::reconstruction)
      .def_readonly("alignments", &MergeResult::alignments)
      .def_readonly("loop_alignments", &MergeResult::loop_alignments)
      .def_readonly("pose_graph", &MergeResult::pose_graph)
      .def_readonly("missing_chunks", &MergeResult::missing_chunks)
      .def_readonly("rejected_predictions", &MergeResult::rejected_predictions)
      .def_readonly("unplaced_images", &MergeResult::unplaced_images)
      .def_readonly("rescue_chunks", &MergeResult::rescue_chunks)
      .def_readonly("georeference", &MergeResult::georeference)
      .def_readonly("refinement", &MergeResult::refinement)
      .def_readonly("point_stride", &MergeResult::point_stride)
      .def_readonly("num_images", &MergeResult::num_images)
      .def("largest_component", &MergeResult::LargestComponent);
  py::class_<PointExportOptions> point_export(m, "PointExportOptions");
  point_export.def(py::init<>())
      .def_readwrite("min_confidence", &PointExportOptions::min_confidence)
      .def_readwrite("voxel_size", &PointExportOptions::voxel_size);
  MakeDataclass(point_export);
  py::class_<EvaluationResult>(m, "EvaluationResult")
      .def_readonly("poses", &EvaluationResult::poses)
      .def_readonly("chamfer", &EvaluationResult::chamfer)
      .def_readonly("extent", &EvaluationResult::extent)
      .def_readonly("ate_relative", &EvaluationResult::ate_relative)
      .def_readonly("reference_unmatched", &EvaluationResult::reference_unmatched);
  m.def("evaluate_against_ground_truth", &EvaluateAgainstGroundTruth, py::arg("reconstruction"), py::arg("images"),
        py::arg("gt_folder"), py::call_guard<py::gil_scoped_release>());
  // The built-in kinds are there from import on, not only once a Pipeline has been made.
  m.def("registered_backbones", [] {
    RegisterBuiltinBackbones();
    return RegisteredBackbones();
  });
  m.def("plan_rescue_chunks", &PlanRescueChunks, py::arg("images"), py::arg("graph"), py::arg("registered"),
        py::arg("anchors_per_image") = 3, py::arg("chunk_budget") = 95, py::arg("first_id") = 0,
        py::arg("context") = 0);

  py::class_<Pipeline>(m, "Pipeline",
                       "Images to a registered reconstruction, stage by stage, in a resumable workspace.\n\n"
                       "    p = g3ar.Pipeline('ws', 'data/tiny', g3ar.PipelineOptions.preset_options('paper'))\n"
                       "    p.run()\n"
                       "    p.merge().reconstruction.points   # (N, 3) numpy array")
      .def(py::init<std::filesystem::path, std::filesystem::path, PipelineOptions>(), py::arg("workspace"),
           py::arg("dataset"), py::arg_v("options", PipelineOptions(), "PipelineOptions()"))
      .def_static("open", &Pipeline::Open, py::arg("workspace"), "A workspace a previous run bound.")
      .def_property_readonly("options", &Pipeline::options)
      .def_property_readonly("dataset", &Pipeline::dataset)
      .def_property_readonly("workspace", [](const Pipeline& p) { return p.workspace().root(); })
      .def("images", &Pipeline::Images, py::return_value_policy::reference_internal,
           py::call_guard<py::gil_scoped_release>())
      .def("graph", &Pipeline::Graph, py::return_value_policy::reference_internal,
           py::call_guard<py::gil_scoped_release>())
      .def("use_graph_executor", &Pipeline::UseGraphExecutor, py::arg("executor"), py::keep_alive<1, 2>(),
           "Build the graph with this GraphExecutor (e.g. g3ar.distributed.RayGraphExecutor); None: here.")
      .def("graph_shard", &Pipeline::GraphShard, py::arg("shard"), py::call_guard<py::gil_scoped_release>(),
           "Shard I/N's part of the first graph step not complete (docs/distributed.md); returns what it did.")
      .def("gather_graph_shards", &Pipeline::GatherGraphShards, py::return_value_policy::reference_internal,
           py::call_guard<py::gil_scoped_release>(),
           "The graph from the shards' files; raises GraphShardsPending while a step misses shards.")
      .def("tasks_for_graph", &Pipeline::TasksForGraph, py::keep_alive<0, 1>(),
           "The images, feature store and options the graph stage's tasks use.")
      .def("plan", &Pipeline::Plan, py::return_value_policy::reference_internal,
           py::call_guard<py::gil_scoped_release>())
      .def(
          "infer",
          [](Pipeline& pipeline, const std::vector<chunk_t>& chunks) {
            return Interruptible<InferenceSummary>(pipeline, [&] { return pipeline.Infer(chunks); });
          },
          py::arg("chunks") = std::vector<chunk_t>(),
          "Predicts the given chunks (all missing ones by default); each prediction is saved as it finishes.")
      .def("use_backbones", &Pipeline::UseBackbones, py::arg("backbones"), py::keep_alive<1, 2>(),
           "Predict with these Backbone objects (one per worker) instead of options.backbone.spec.")
      .def("use_inference_executor", &Pipeline::UseInferenceExecutor, py::arg("executor"), py::keep_alive<1, 2>(),
           "Predict chunks with this InferenceExecutor (e.g. g3ar.distributed.RayInferenceExecutor); None: here.")
      .def(
          "predict_chunk_to",
          [](Pipeline& pipeline, const Chunk& chunk, const std::filesystem::path& path) {
            InferenceOutcome outcome;
            {
              py::gil_scoped_release release;
              outcome = pipeline.PredictChunkTo(chunk, path);
            }
            // A plain dict: it crosses from a worker to the driver (InferenceOutcome(**it)).
            py::dict out;
            out["chunk_id"] = outcome.record.chunk_id;
            out["num_images"] = outcome.record.num_images;
            out["attempts"] = outcome.record.attempts;
            out["seconds"] = outcome.record.seconds;
            out["succeeded"] = outcome.record.succeeded;
            out["peak_rss_bytes"] = outcome.record.peak_rss_bytes;
            out["backbone"] = outcome.backbone;
            out["host"] = outcome.host;
            out["registered"] = outcome.registered;
            return out;
          },
          py::arg("chunk"), py::arg("path"),
          "A worker's task: predicts the chunk (the first use_backbones backbone, else options.backbone's) and "
          "saves it to path; no workspace lock. Returns InferenceOutcome's fields as a dict.")
      .def("predicted_chunks", &Pipeline::PredictedChunks, py::call_guard<py::gil_scoped_release>(),
           "Chunks whose saved prediction belongs to the current plan and backbone.")
      .def(
          "prediction",
          [](Pipeline& pipeline, chunk_t chunk) {
            const std::filesystem::path path = pipeline.workspace().PredictionPath(chunk);
            G3AR_CHECK_ARG(std::filesystem::exists(path), "chunk {} has no prediction in {}", chunk,
                           pipeline.workspace().root().string());
            return ChunkPrediction::Load(path);
          },
          py::arg("chunk"), "One chunk's saved prediction (rasters as numpy arrays).")
      .def("merge", &Pipeline::Merge, py::return_value_policy::reference_internal,
           py::call_guard<py::gil_scoped_release>())
      .def(
          "run",
          [](Pipeline& pipeline, std::optional<Stage> from) {
            return Interruptible<std::vector<StageRun>>(pipeline, [&] { return pipeline.Run(from); });
          },
          py::arg("from_stage") = py::none(), "Every stage; from_stage redoes that stage and those after it.")
      .def("forget", &Pipeline::Forget, py::arg("stage"))
      .def("export", &Pipeline::Export, py::arg("format"), py::arg("out"), py::arg("component") = py::none(),
           py::arg_v("points", PointExportOptions(), "PointExportOptions()"), py::arg("crs") = "",
           py::call_guard<py::gil_scoped_release>(),
           "Writes the reconstruction in `format` to `out`; crs: 'enu', 'utm' or 'EPSG:<code>' (default: utm for "
           "las, enu otherwise). A georeferenced component also gets WS/exports/georeference.json.")
      .def(
          "evaluate",
          [](Pipeline& pipeline, const std::filesystem::path& gt_folder,
             const std::optional<std::filesystem::path>& metrics_path) {
            // None, not an empty path: pybind11 gives Path('') to C++ as ".".
            return pipeline.Evaluate(gt_folder, metrics_path.value_or(std::filesystem::path()));
          },
          py::arg("gt_folder"), py::arg("metrics_path") = py::none(), py::call_guard<py::gil_scoped_release>(),
          "Evaluates the merge against gt_folder; the metrics go to metrics_path (default: "
          "WS/eval/metrics.json; a read-only workspace is evaluated without writing them).")
      .def_property_readonly("stage_runs", &Pipeline::stage_runs)
      .def("write_summary", &Pipeline::WriteSummary);

  m.def(
      "run_command_line",
      [](const std::vector<std::string>& args,
         std::function<std::vector<Backbone*>(const std::string&, size_t)> make_backbones,
         std::function<int(const std::vector<std::string>&)> report, const std::string& program,
         std::function<GraphExecutor*(const std::string&, const std::string&, const std::string&)> make_graph_executor,
         std::function<InferenceExecutor*(const std::string&, const std::string&, const std::string&,
                                          const BackboneStageOptions&)>
             make_inference_executor) {
        CommandLineHooks hooks;
        hooks.make_backbones = std::move(make_backbones);
        hooks.make_graph_executor = std::move(make_graph_executor);
        hooks.make_inference_executor = std::move(make_inference_executor);
        hooks.report = std::move(report);
        hooks.program = program;
        py::gil_scoped_release release;
        return RunCommandLine(args, hooks);
      },
      py::arg("args"), py::arg("make_backbones") = nullptr, py::arg("report") = nullptr,
      py::arg("program") = "g3ar", py::arg("make_graph_executor") = nullptr, py::arg("make_inference_executor") = nullptr,
      "The g3ar command line (what `python -m g3ar` runs); returns the exit code.");
  m.def("parse_chunk_list", &ParseChunkList, py::arg("text"));
  m.def(
      "set_thread_limit",
      [](int max_threads) {
        if (max_threads > 0) {
          ApplyThreadLimit(max_threads);
        } else {
          RemoveThreadLimit();
        }
      },
      py::arg("max_threads"),
      "The process's thread limit, as `--threads N`: g3ar's pools, OpenCV's and the backbones' "
      "torch pools stay within it; <= 0 removes it. PipelineOptions.num_threads > 0 sets it too.");
  m.def("thread_limit", &ThreadLimit, "The process's thread limit (0: none).");
}

}  // namespace g3ar::bindings
