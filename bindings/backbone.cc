#include <pybind11/stl_bind.h>

#include <pybind11/functional.h>

#include "g3ar/backbone/backbone.h"
#include "g3ar/backbone/chunk_prediction.h"
#include "g3ar/backbone/chunk_scheduler.h"
#include "g3ar/backbone/classical_backbone.h"
#include "g3ar/backbone/inference_executor.h"
#include "g3ar/backbone/model_input.h"
#include "helpers.h"

PYBIND11_MAKE_OPAQUE(std::vector<g3ar::ImagePrediction>)

namespace g3ar::bindings {
namespace {

// Lets a Python class implement Backbone (name() and predict()), so Python backbones run in the
// C++ scheduler and pipeline; calls from C++ threads take the GIL.
class PyBackbone : public Backbone {
 public:
  using Backbone::Backbone;
  std::string Name() const override { PYBIND11_OVERRIDE_PURE_NAME(std::string, Backbone, "name", Name); }
  ChunkPrediction Predict(const ImageCollection& images, const Chunk& chunk) override {
    PYBIND11_OVERRIDE_PURE_NAME(ChunkPrediction, Backbone, "predict", Predict, images, chunk);
  }
};

// Lets a Python class decide where chunk inference runs (g3ar.distributed.RayInferenceExecutor).
class PyInferenceExecutor : public InferenceExecutor {
 public:
  std::vector<InferenceOutcome> Predict(const std::string& workspace, const std::vector<InferenceTask>& tasks,
                                        const std::function<bool()>& cancelled) override {
    PYBIND11_OVERRIDE_PURE_NAME(std::vector<InferenceOutcome>, InferenceExecutor, "predict", Predict, workspace, tasks,
                                cancelled);
  }
};

}  // namespace

void BindBackbone(py::module_& m) {
  py::enum_<ScaleKind> scale_kind(m, "ScaleKind");
  scale_kind.value("relative", ScaleKind::kRelative).value("metric", ScaleKind::kMetric);
  AcceptStringNames(scale_kind, &ScaleKindFromName, &ScaleKindName);
  py::enum_<ConfidenceKind> confidence_kind(m, "ConfidenceKind");
  confidence_kind.value("exp_plus_one", ConfidenceKind::kExpPlusOne)
      .value("sigmoid", ConfidenceKind::kSigmoid)
      .value("classical", ConfidenceKind::kClassical)
      .value("other", ConfidenceKind::kOther);
  AcceptStringNames(confidence_kind, &ConfidenceKindFromName, &ConfidenceKindName);

  py::class_<ModelToOriginal> mapping(
      m, "ModelToOriginal", "x_orig = scale_x * x_model + offset_x (and likewise for y).");
  mapping.def(py::init<>())
      .def_readwrite("scale_x", &ModelToOriginal::scale_x)
      .def_readwrite("scale_y", &ModelToOriginal::scale_y)
      .def_readwrite("offset_x", &ModelToOriginal::offset_x)
      .def_readwrite("offset_y", &ModelToOriginal::offset_y)
      .def_readwrite("original_width", &ModelToOriginal::original_width)
      .def_readwrite("original_height", &ModelToOriginal::original_height)
      .def("apply", &ModelToOriginal::Apply, py::arg("model_pixel"))
      .def("invert", &ModelToOriginal::Invert, py::arg("original_pixel"));
  MakeDataclass(mapping);

  py::class_<ImagePrediction> image(
      m, "ImagePrediction",
      "One image of a chunk prediction. Rasters are numpy views (H, W); assign new arrays to "
      "change them. Sparse samples are set with set_keypoints().");
  image.def(py::init<>())
      .def_readwrite("image_id", &ImagePrediction::image_id)
      .def_readwrite("registered", &ImagePrediction::registered)
      .def_readwrite("cam_from_chunk", &ImagePrediction::cam_from_chunk)
      .def_readwrite("K", &ImagePrediction::K)
      .def_readwrite("to_original", &ImagePrediction::to_original)
      .def_readwrite("depth", &ImagePrediction::depth)
      .def_readwrite("confidence", &ImagePrediction::confidence)
      .def_readwrite("confidence_normalized", &ImagePrediction::confidence_normalized)
      .def_readwrite("valid", &ImagePrediction::valid)
      .def_readwrite("points", &ImagePrediction::points)
      .def_readwrite("colors", &ImagePrediction::colors)
      .def_property_readonly("is_dense", &ImagePrediction::IsDense)
      .def_readonly("unread_samples", &ImagePrediction::unread_samples,
                    "point samples of rasters ChunkPrediction.load(rasters_of=...) left out")
      .def_property_readonly("num_keypoints", [](const ImagePrediction& p) { return p.keypoints.size(); })
      .def_property_readonly("keypoint_ids",
                             [](const ImagePrediction& p) {
                               Eigen::Matrix<uint32_t, Eigen::Dynamic, 1> ids(p.keypoints.size());
                               for (size_t k = 0; k < p.keypoints.size(); ++k) ids[k] = p.keypoints[k].keypoint_id;
                               return ids;
                             })
      .def_property_readonly("keypoint_uv",
                             [](const ImagePrediction& p) {
                               Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor> uv(p.keypoints.size(), 2);
                               for (size_t k = 0; k < p.keypoints.size(); ++k) uv.row(k) << p.keypoints[k].u, p.keypoints[k].v;
                               return uv;
                             })
      .def_property_readonly("keypoint_depth",
                             [](const ImagePrediction& p) {
                               Eigen::VectorXd depth(p.keypoints.size());
                               for (size_t k = 0; k < p.keypoints.size(); ++k) depth[k] = p.keypoints[k].depth;
                               return depth;
                             })
      .def_property_readonly("keypoint_confidence",
                             [](const ImagePrediction& p) {
                               Eigen::VectorXf confidence(p.keypoints.size());
                               for (size_t k = 0; k < p.keypoints.size(); ++k) confidence[k] = p.keypoints[k].confidence;
                               return confidence;
                             })
      .def("set_keypoints",
           [](ImagePrediction& p, const Eigen::Matrix<uint32_t, Eigen::Dynamic, 1>& ids,
              const Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor>& uv, const Eigen::VectorXd& depth,
              const Eigen::VectorXf& confidence) {
             const Eigen::Index n = ids.size();
             G3AR_CHECK_ARG(uv.rows() == n && depth.size() == n && confidence.size() == n,
                            "set_keypoints: {} ids but {} uv rows, {} depths, {} confidences", n, uv.rows(),
                            depth.size(), confidence.size());
             p.keypoints.resize(n);
             for (Eigen::Index k = 0; k < n; ++k) {
               p.keypoints[k] = {ids[k], confidence[k], uv(k, 0), uv(k, 1), depth[k]};
             }
           },
           py::arg("ids"), py::arg("uv"), py::arg("depth"), py::arg("confidence"))
      .def("point_in_chunk", &ImagePrediction::PointInChunk, py::arg("u"), py::arg("v"), py::arg("depth"),
           "X_chunk = chunk_from_cam (depth K^-1 [u, v, 1])")
      .def("__repr__", [](const ImagePrediction& p) {
        return "ImagePrediction(image_id=" + std::to_string(p.image_id) +
               ", registered=" + (p.registered ? "True" : "False") +
               (p.IsDense() ? ", dense " + std::to_string(p.depth.rows()) + "x" + std::to_string(p.depth.cols())
                            : ", " + std::to_string(p.keypoints.size()) + " keypoints") + ")";
      });

  py::bind_vector<std::vector<ImagePrediction>>(m, "ImagePredictionList");

  py::class_<ChunkPrediction>(m, "ChunkPrediction", "A backbone's prediction of one chunk.")
      .def(py::init<>())
      .def_readwrite("chunk_id", &ChunkPrediction::chunk_id)
      .def_readwrite("backbone", &ChunkPrediction::backbone)
      .def_readwrite("height", &ChunkPrediction::height)
      .def_readwrite("width", &ChunkPrediction::width)
      .def_readwrite("scale_kind", &ChunkPrediction::scale_kind)
      .def_readwrite("confidence_kind", &ChunkPrediction::confidence_kind)
      .def_readwrite("pixel_convention", &ChunkPrediction::pixel_convention)
      .def_readwrite("images", &ChunkPrediction::images)
      .def("check", &ChunkPrediction::Check)
      .def("find_image", &ChunkPrediction::FindImage, py::arg("image_id"),
           py::return_value_policy::reference_internal)
      .def_property_readonly("num_registered", &ChunkPrediction::NumRegistered)
      .def("save", &ChunkPrediction::Save, py::arg("path"))
      .def_static(
          "load",
          [](const std::filesystem::path& path, std::optional<std::set<image_t>> rasters_of) {
            return rasters_of ? ChunkPrediction::Load(path, *rasters_of) : ChunkPrediction::Load(path);
          },
          py::arg("path"), py::arg("rasters_of") = py::none(),
          "Reads a prediction file; with rasters_of, only those images' rasters (the others keep their poses).")
      .def("__repr__", [](const ChunkPrediction& p) {
        return "ChunkPrediction(chunk_id=" + std::to_string(p.chunk_id) + ", backbone='" + p.backbone +
               "', images=" + std::to_string(p.images.size()) + ", resolution=" + std::to_string(p.height) +
               "x" + std::to_string(p.width) + ")";
      });
  m.def("normalized_confidence", py::vectorize(&NormalizedConfidence), py::arg("kind"), py::arg("raw"),
        "raw confidences (a number or an array) of `kind` mapped to [0, 1]");

  py::class_<Backbone, PyBackbone>(m, "Backbone",
                                   "Base of backbones; subclass it in Python with name() and predict(images, chunk).")
      .def(py::init<>())
      .def("name", &Backbone::Name)
      .def("predict", &Backbone::Predict, py::arg("images"), py::arg("chunk"));
  m.def("check_prediction_for_chunk", &CheckPredictionForChunk, py::arg("prediction"), py::arg("chunk"));

  py::enum_<ResizeRule> rule(m, "ResizeRule");
  rule.value("vggt_crop", ResizeRule::kVggtCrop)
      .value("vggt_pad", ResizeRule::kVggtPad)
      .value("pixel_limit", ResizeRule::kPixelLimit)
      .value("upper_bound_resize", ResizeRule::kUpperBoundResize);
  AcceptStringNames(rule, &ResizeRuleFromName, &ResizeRuleName);
  py::class_<ModelInputOptions> input(m, "ModelInputOptions");
  input.def(py::init<>())
      .def_readwrite("rule", &ModelInputOptions::rule)
      .def_readwrite("target_size", &ModelInputOptions::target_size)
      .def_readwrite("patch_size", &ModelInputOptions::patch_size)
      .def_readwrite("pixel_limit", &ModelInputOptions::pixel_limit)
      .def_readwrite("pad_value", &ModelInputOptions::pad_value)
      .def_readwrite("convention", &ModelInputOptions::convention);
  MakeDataclass(input);
  py::class_<ModelInputLayout>(m, "ModelInputLayout")
      .def_readonly("original_width", &ModelInputLayout::original_width)
      .def_readonly("original_height", &ModelInputLayout::original_height)
      .def_readonly("resized_width", &ModelInputLayout::resized_width)
      .def_readonly("resized_height", &ModelInputLayout::resized_height)
      .def_readonly("left", &ModelInputLayout::left)
      .def_readonly("top", &ModelInputLayout::top)
      .def_readonly("model_width", &ModelInputLayout::model_width)
      .def_readonly("model_height", &ModelInputLayout::model_height)
      .def("to_original", &ModelInputLayout::ToOriginal, py::arg("convention"));
  m.def("plan_model_input", &PlanModelInput, py::arg("width"), py::arg("height"), py::arg("options"));
  m.def(
      "load_model_inputs",
      [](const ImageCollection& images, const std::vector<image_t>& ids, const ModelInputOptions& options) {
        ModelInputBatch batch;
        {
          py::gil_scoped_release release;
          batch = LoadModelInputs(images, ids, options);
        }
        py::array_t<float> array({batch.count, 3, batch.height, batch.width});
        std::copy(batch.data.begin(), batch.data.end(), array.mutable_data());
        return py::make_tuple(array, batch.layouts);
      },
      py::arg("images"), py::arg("image_ids"), py::arg("options"),
      "([S, 3, H, W] float32 RGB in [0, 1], layouts): the images as a network takes them");

  m.def("assign_longest_processing_time", &AssignLongestProcessingTime, py::arg("costs"), py::arg("bins"));
  py::class_<ChunkSchedulerOptions> scheduler_options(m, "ChunkSchedulerOptions");
  scheduler_options.def(py::init<>()).def_readwrite("max_attempts", &ChunkSchedulerOptions::max_attempts);
  MakeDataclass(scheduler_options);
  py::class_<ChunkRunRecord>(m, "ChunkRunRecord")
      .def_readonly("chunk_id", &ChunkRunRecord::chunk_id)
      .def_readonly("num_images", &ChunkRunRecord::num_images)
      .def_readonly("device", &ChunkRunRecord::device)
      .def_readonly("attempts", &ChunkRunRecord::attempts)
      .def_readonly("seconds", &ChunkRunRecord::seconds)
      .def_readonly("succeeded", &ChunkRunRecord::succeeded)
      .def_readonly("error", &ChunkRunRecord::error)
      .def_readonly("peak_rss_bytes", &ChunkRunRecord::peak_rss_bytes);
  py::class_<InferenceTask>(m, "InferenceTask", "A chunk to predict and the path its prediction is saved to.")
      .def_readonly("chunk", &InferenceTask::chunk)
      .def_property_readonly("path", [](const InferenceTask& t) { return t.path.string(); });
  py::class_<InferenceOutcome>(m, "InferenceOutcome", "What became of one InferenceTask (attempts 0: not started).")
      .def(py::init([](chunk_t chunk_id, size_t num_images, size_t device, int attempts, double seconds, bool succeeded,
                       std::string error, size_t peak_rss_bytes, std::string backbone, std::string host,
                       std::vector<image_t> registered) {
             InferenceOutcome outcome;
             outcome.record = {chunk_id, num_images, device, attempts, seconds, succeeded, std::move(error),
                               peak_rss_bytes};
             outcome.backbone = std::move(backbone);
             outcome.host = std::move(host);
             outcome.registered = std::move(registered);
             return outcome;
           }),
           py::kw_only(), py::arg("chunk_id"), py::arg("num_images") = 0, py::arg("device") = 0,
           py::arg("attempts") = 0, py::arg("seconds") = 0.0, py::arg("succeeded") = false,
           py::arg("error") = "", py::arg("peak_rss_bytes") = 0, py::arg("backbone") = "", py::arg("host") = "",
           py::arg("registered") = std::vector<image_t>())
      .def_readonly("record", &InferenceOutcome::record)
      .def_readonly("backbone", &InferenceOutcome::backbone)
      .def_readonly("host", &InferenceOutcome::host)
      .def_readonly("registered", &InferenceOutcome::registered);
  py::class_<InferenceExecutor, PyInferenceExecutor>(
      m, "InferenceExecutor",
      "Where chunk inference runs. Subclass it and implement predict(workspace, tasks, cancelled) -> "
      "list[InferenceOutcome], one per task in order, each prediction saved to its task's path (workers: "
      "Pipeline.predict_chunk_to); give it to Pipeline.use_inference_executor.")
      .def(py::init<>())
      .def("predict", &InferenceExecutor::Predict, py::arg("workspace"), py::arg("tasks"), py::arg("cancelled"));
  py::class_<ChunkRunResult>(m, "ChunkRunResult")
      .def_readonly("predictions", &ChunkRunResult::predictions)
      .def_readonly("records", &ChunkRunResult::records)
      .def_readonly("failed", &ChunkRunResult::failed)
      .def_readonly("cancelled", &ChunkRunResult::cancelled)
      .def_readonly("seconds", &ChunkRunResult::seconds);
  py::class_<ChunkScheduler>(m, "ChunkScheduler",
                             "Runs chunks on several devices (one backbone each): LPT by image count, one retry.")
      .def(py::init<std::vector<Backbone*>, const ChunkSchedulerOptions&>(), py::arg("backbones"),
           py::arg_v("options", ChunkSchedulerOptions(), "ChunkSchedulerOptions()"), py::keep_alive<1, 2>())
      .def(
          "run",
          [](const ChunkScheduler& scheduler, const ImageCollection& images, const std::vector<Chunk>& chunks,
             const std::function<void(const ChunkPrediction&)>& on_prediction, bool keep_predictions) {
            ChunkRunControl control;
            control.keep_predictions = keep_predictions;
            return scheduler.Run(images, chunks, on_prediction, control);
          },
          py::arg("images"), py::arg("chunks"), py::arg_v("on_prediction", nullptr, "None"),
          py::arg("keep_predictions") = true, py::call_guard<py::gil_scoped_release>(),
          "keep_predictions=False: predictions reach only on_prediction (the result holds none).")
      .def_property_readonly("num_devices", &ChunkScheduler::NumDevices);
}

void BindClassicalBackbone(py::module_& m) {
  py::class_<BundleAdjustmentOptions> ba(m, "BundleAdjustmentOptions");
  ba.def(py::init<>())
      .def_readwrite("loss_scale_px", &BundleAdjustmentOptions::loss_scale_px)
      .def_readwrite("refine_focal", &BundleAdjustmentOptions::refine_focal)
      .def_readwrite("refine_principal_point", &BundleAdjustmentOptions::refine_principal_point)
      .def_readwrite("refine_distortion", &BundleAdjustmentOptions::refine_distortion)
      .def_readwrite("refine_k2", &BundleAdjustmentOptions::refine_k2)
      .def_readwrite("max_iterations", &BundleAdjustmentOptions::max_iterations)
      .def_readwrite("function_tolerance", &BundleAdjustmentOptions::function_tolerance)
      .def_readwrite("prior_loss_scale", &BundleAdjustmentOptions::prior_loss_scale)
      .def_readwrite("num_threads", &BundleAdjustmentOptions::num_threads)
      .def("check", &BundleAdjustmentOptions::Check);
  MakeDataclass(ba);
  py::class_<MapperOptions> mapper(m, "MapperOptions", "Incremental SfM of one chunk (classical backbone).");
  mapper.def(py::init<>())
      .def_readwrite("min_init_inliers", &MapperOptions::min_init_inliers)
      .def_readwrite("min_init_angle_deg", &MapperOptions::min_init_angle_deg)
      .def_readwrite("max_init_pairs", &MapperOptions::max_init_pairs)
      .def_readwrite("min_pnp_inliers", &MapperOptions::min_pnp_inliers)
      .def_readwrite("min_pnp_inlier_ratio", &MapperOptions::min_pnp_inlier_ratio)
      .def_readwrite("min_two_view_inliers", &MapperOptions::min_two_view_inliers)
      .def_readwrite("min_two_view_points", &MapperOptions::min_two_view_points)
      .def_readwrite("ransac_error_px", &MapperOptions::ransac_error_px)
      .def_readwrite("max_reprojection_error_px", &MapperOptions::max_reprojection_error_px)
      .def_readwrite("min_triangulation_angle_deg", &MapperOptions::min_triangulation_angle_deg)
      .def_readwrite("min_image_observations", &MapperOptions::min_image_observations)
      .def_readwrite("min_image_inlier_ratio", &MapperOptions::min_image_inlier_ratio)
      .def_readwrite("local_ba_images", &MapperOptions::local_ba_images)
      .def_readwrite("local_ba_iterations", &MapperOptions::local_ba_iterations)
      .def_readwrite("global_ba_growth", &MapperOptions::global_ba_growth)
      .def_readwrite("global_ba_iterations", &MapperOptions::global_ba_iterations)
      .def_readwrite("global_ba_tolerance", &MapperOptions::global_ba_tolerance)
      .def_readwrite("final_ba_iterations", &MapperOptions::final_ba_iterations)
      .def_readwrite("final_ba_tolerance", &MapperOptions::final_ba_tolerance)
      .def_readwrite("ba_max_points", &MapperOptions::ba_max_points)
      .def_readwrite("intermediate_ba_max_points", &MapperOptions::intermediate_ba_max_points)
      .def_readwrite("bundle_adjustment", &MapperOptions::bundle_adjustment)
      .def_readwrite("max_models", &MapperOptions::max_models)
      .def_readwrite("min_model_fraction", &MapperOptions::min_model_fraction)
      .def_readwrite("estimate_unknown_focal", &MapperOptions::estimate_unknown_focal)
      .def("check", &MapperOptions::Check);
  MakeDataclass(mapper);
  py::class_<ClassicalBackboneOptions> options(m, "ClassicalBackboneOptions");
  options.def(py::init<>())
      .def_readwrite("mapper", &ClassicalBackboneOptions::mapper)
      .def_readwrite("default_focal_factor", &ClassicalBackboneOptions::default_focal_factor)
      .def_readwrite("verify_new_pairs", &ClassicalBackboneOptions::verify_new_pairs)
      .def_readwrite("min_common_neighbours", &ClassicalBackboneOptions::min_common_neighbours)
      .def_readwrite("max_new_pairs_per_image", &ClassicalBackboneOptions::max_new_pairs_per_image)
      .def_readwrite("bridge_pairs_per_image", &ClassicalBackboneOptions::bridge_pairs_per_image)
      .def_readwrite("weak_image_pairs", &ClassicalBackboneOptions::weak_image_pairs)
      .def_readwrite("weak_pair_min_inliers", &ClassicalBackboneOptions::weak_pair_min_inliers)
      .def_readwrite("verification", &ClassicalBackboneOptions::verification)
      .def_readwrite("confidence_error_px", &ClassicalBackboneOptions::confidence_error_px)
      .def("check", &ClassicalBackboneOptions::Check);
  MakeDataclass(options);
  py::class_<ClassicalChunkReport> report(m, "ClassicalChunkReport", "What one classical Predict did.");
  report.def(py::init<>())
      .def_readonly("chunk_id", &ClassicalChunkReport::chunk_id)
      .def_readonly("images", &ClassicalChunkReport::images)
      .def_readonly("registered", &ClassicalChunkReport::registered)
      .def_readonly("graph_pairs", &ClassicalChunkReport::graph_pairs)
      .def_readonly("new_pairs_tried", &ClassicalChunkReport::new_pairs_tried)
      .def_readonly("new_pairs_verified", &ClassicalChunkReport::new_pairs_verified)
      .def_readonly("match_components", &ClassicalChunkReport::match_components)
      .def_readonly("bridge_pairs", &ClassicalChunkReport::bridge_pairs)
      .def_readonly("weak_pairs", &ClassicalChunkReport::weak_pairs)
      .def_readonly("tracks", &ClassicalChunkReport::tracks)
      .def_readonly("points", &ClassicalChunkReport::points)
      .def_readonly("observations", &ClassicalChunkReport::observations)
      .def_readonly("mean_reprojection_error_px", &ClassicalChunkReport::mean_reprojection_error_px)
      .def_readonly("cameras", &ClassicalChunkReport::cameras)
      .def_readonly("focal_sources", &ClassicalChunkReport::focal_sources)
      .def_readonly("seconds_features", &ClassicalChunkReport::seconds_features)
      .def_readonly("seconds_verification", &ClassicalChunkReport::seconds_verification)
      .def_readonly("seconds_mapping", &ClassicalChunkReport::seconds_mapping)
      .def_readonly("seconds_total", &ClassicalChunkReport::seconds_total);
  py::class_<ClassicalBackbone, Backbone>(
      m, "ClassicalBackbone",
      "Chunk-local structure from motion on the CPU from the graph's features and verified matches "
      "(sparse predictions: keypoint samples with ids shared across chunks).")
      .def(py::init<const FeatureStore&, const Matcher&, const GraphBuildResult&, ClassicalBackboneOptions>(),
           py::arg("features"), py::arg("matcher"), py::arg("graph"),
           py::arg_v("options", ClassicalBackboneOptions(), "ClassicalBackboneOptions()"), py::keep_alive<1, 2>(),
           py::keep_alive<1, 3>(), py::keep_alive<1, 4>())
      .def_property_readonly("last_report", &ClassicalBackbone::last_report)
      .def_property_readonly("options", &ClassicalBackbone::options);
}

}  // namespace g3ar::bindings
