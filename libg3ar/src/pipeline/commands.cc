// What the g3ar command's subcommands print and the ones that run outside a pipeline (synth,
// info, report); command_line.cc parses the arguments and calls them.
#include "commands.h"

#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>

#include <fmt/format.h>

#include "g3ar/core/error.h"
#include "g3ar/core/logging.h"
#include "g3ar/core/threading.h"
#include "g3ar/synth/survey.h"

namespace g3ar {
namespace fs = std::filesystem;
namespace {

std::string Bytes(size_t bytes) {
  if (bytes >= (size_t{1} << 30)) return fmt::format("{:.2f} GiB", bytes / double(size_t{1} << 30));
  return fmt::format("{:.0f} MiB", bytes / double(size_t{1} << 20));
}

}  // namespace

std::vector<Backbone*> PythonBackbones(const BackboneStageOptions& backbone, const CommandLineHooks& hooks) {
  if (backbone.Kind() != "python") return {};
  G3AR_CHECK_ARG(static_cast<bool>(hooks.make_backbones),
                 "backbone '{}': Python backbones run from `python -m g3ar` (this is the native g3ar)", backbone.spec);
  const size_t workers = backbone.num_workers == -1 ? 1 : static_cast<size_t>(backbone.num_workers);
  return hooks.make_backbones(backbone.spec, workers);
}

void AttachBackbones(Pipeline* pipeline, const CommandLineHooks& hooks) {
  std::vector<Backbone*> backbones = PythonBackbones(pipeline->options().backbone, hooks);
  if (!backbones.empty()) pipeline->UseBackbones(std::move(backbones));
}

void PrintInference(const InferenceSummary& summary) {
  std::printf("infer: %zu of %zu requested chunks predicted now, %zu already present", summary.inferred,
              summary.requested, summary.reused);
  if (!summary.failed.empty()) std::printf(", failed: %s", fmt::format("{}", fmt::join(summary.failed, ",")).c_str());
  if (!summary.missing.empty()) {
    std::printf("; %zu of %zu planned chunks still missing", summary.missing.size(), summary.planned);
  }
  if (!summary.rescue_chunks.empty()) {
    std::printf("; %zu rescue chunks for %zu images no prediction registered", summary.rescue_chunks.size(),
                summary.rescue_images);
  }
  std::printf("\n");
}

void PrintEvaluation(const EvaluationResult& result) {
  const PoseEvaluation& poses = result.poses;
  std::printf("eval: coverage %.1f%% (%zu / %zu ground-truth images), ATE RMSE %.4g (%.3f%% of the %.4g extent), "
              "rotation error %.3f deg mean / %.3f max",
              100.0 * poses.coverage, poses.num_registered, poses.num_reference, poses.ate_rmse,
              100.0 * result.ate_relative, result.extent, poses.rotation_error_mean_deg, poses.rotation_error_max_deg);
  if (result.chamfer) {
    std::printf(", Chamfer-L1 %.4g (points to the surface: median %.3g, %.1f%% beyond 2, %.1f%% beyond 5)",
                result.chamfer->chamfer_l1, result.chamfer->accuracy_median, 100.0 * result.chamfer->beyond_2m,
                100.0 * result.chamfer->beyond_5m);
  }
  std::printf("\n");
}

void PrintSummary(Pipeline& pipeline, const MergeResult* merge, double seconds) {
  std::printf("%-8s %-7s %10s %12s\n", "stage", "status", "seconds", "peak memory");
  size_t peak = 0;
  for (const StageRun& run : pipeline.stage_runs()) {
    std::printf("%-8s %-7s %10.2f %12s\n", StageName(run.stage), run.reused ? "reused" : "ran", run.seconds,
                Bytes(run.peak_rss_bytes).c_str());
    peak = std::max(peak, run.peak_rss_bytes);
  }
  std::printf("%-8s %-7s %10.2f %12s\n", "total", "", seconds, Bytes(std::max(peak, PeakResidentBytes())).c_str());
  if (merge != nullptr) {
    const Reconstruction& model = merge->reconstruction;
    size_t failed = 0, chunks = merge->missing_chunks.size();
    for (const EdgeAlignment& alignment : merge->alignments) failed += !alignment.ok();
    for (const ReconstructionComponent& c : model.components) chunks += c.chunks.size();
    std::printf("registered %zu of %zu images (%.1f%%) in %zu component(s); %zu chunks (%zu missing, %zu rescue), "
                "%zu of %zu alignments failed; %zu points\n",
                model.NumImages(), merge->num_images,
                merge->num_images ? 100.0 * model.NumImages() / merge->num_images : 0.0, model.components.size(),
                chunks, merge->missing_chunks.size(), merge->rescue_chunks.size(), failed, merge->alignments.size(),
                model.NumPoints());
    for (const GeoreferenceResult& g : merge->georeference) {
      std::printf("georeferenced component %u to local ENU (origin %.7f, %.7f, %.1f m): %zu GPS images, camera-to-GPS "
                  "%.2f m median\n",
                  g.component, g.origin.x(), g.origin.y(), g.origin.z(), g.num_images, g.median_error_m);
    }
    if (merge->refinement) {
      const RefineSummary& r = *merge->refinement;
      size_t filtered = 0;
      for (const RefineRound& round : r.rounds) filtered += round.filtered_observations;
      std::printf("refined (%s): %zu sparse points, %zu observations, reprojection RMSE %.3f -> %.3f px (mean %.3f px) "
                  "in %zu rounds, %zu cameras, %zu observations filtered, %.1f s%s%s\n",
                  r.applied ? "kept" : "rejected", r.points, r.observations, r.initial_rmse_px, r.final_rmse_px,
                  r.mean_error_px, r.rounds.size(), r.cameras, filtered, r.seconds, r.message.empty() ? "" : "; ",
                  r.message.c_str());
      if (!r.registered_images.empty()) {
        std::printf("placed by the refinement (PnP on the refined model): %zu images (%s)%s\n", r.registered_images.size(),
                    fmt::format("{}", fmt::join(r.registered_images, ", ")).c_str(),
                    r.gps_checked_images.empty()
                        ? ""
                        : fmt::format("; with fewer points, checked by GPS: {}", fmt::join(r.gps_checked_images, ", "))
                              .c_str());
      }
      if (!r.replaced_images.empty()) {
        std::printf("placed again by the refinement (a few points held the merged pose): %zu images (%s)\n",
                    r.replaced_images.size(), fmt::format("{}", fmt::join(r.replaced_images, ", ")).c_str());
      }
      // The images with their file names (the merge has the collection loaded already).
      const auto label = [&](image_t image) { return pipeline.Images().Label(image); };
      for (const auto& [image, reason] : r.weak_images) {
        std::printf("merged pose kept, held by a few points only: image %s: %s\n", label(image).c_str(),
                    reason.c_str());
      }
      for (const auto& [image, reason] : r.unplaced) {
        std::printf("not placed: image %s: %s\n", label(image).c_str(), reason.c_str());
      }
    }
  }
}

int Synth(const std::string& preset, uint64_t seed, const fs::path& out, const DatasetWriteOptions& write) {
  const auto start = std::chrono::steady_clock::now();
  const SyntheticSurvey survey = SyntheticSurvey::Make(SurveyOptions::Preset(preset, seed));
  const size_t written = survey.WriteDataset(out, write);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf("synth: %zu images, %zu flights, %zu scene triangles -> %s (%.1f s)\n", written,
              survey.options().flights.size(), survey.scene().triangles().size(), out.c_str(), seconds);
  return 0;
}

int Info(const fs::path& workspace) {
  RegisterBuiltinBackbones();
  std::printf("g3ar %s\npipeline presets: %s\nbackbones: %s, python:MODULE.CLASS (python -m g3ar)\n", kVersion,
              fmt::format("{}", fmt::join(PipelineOptions::PresetNames(), ", ")).c_str(),
              fmt::format("{}", fmt::join(RegisteredBackbones(), ", ")).c_str());
  std::printf("synthetic presets:");
  for (const std::string& name : SurveyOptions::PresetNames()) {
    const SurveyOptions options = SurveyOptions::Preset(name);
    const SyntheticSurvey survey = SyntheticSurvey::Make(options);
    std::printf("\n  %-6s %5zu images, %zu flights, %zu triangles", name.c_str(), survey.images().size(),
                options.flights.size(), survey.scene().triangles().size());
  }
  std::printf("\n");
  if (workspace.empty()) return 0;
  const Workspace ws(workspace);
  Pipeline pipeline = Pipeline::Open(workspace);
  std::printf("workspace %s: dataset %s, preset %s, backbone %s\n", workspace.c_str(), pipeline.dataset().c_str(),
              pipeline.options().preset.c_str(), pipeline.options().backbone.spec.c_str());
  for (int s = 0; s < kNumStages; ++s) {
    const auto record = ws.ReadRecord(static_cast<Stage>(s));
    if (record) {
      std::printf("  %-8s done %s (%.1f s, %s)\n", StageName(static_cast<Stage>(s)), record->finished_at.c_str(),
                  record->seconds, Bytes(record->peak_rss_bytes).c_str());
    } else {
      std::printf("  %-8s not done\n", StageName(static_cast<Stage>(s)));
    }
  }
  return 0;
}

int RunReport(const std::vector<std::string>& args, const CommandLineHooks& hooks) {
  if (hooks.report) return hooks.report(args);
  const char* python = std::getenv("G3AR_REPORT_PYTHON");
  const std::string interpreter = python != nullptr && *python != '\0' ? python
                                  : !hooks.report_python.empty()      ? hooks.report_python
                                                                       : "python3";
  std::vector<std::string> command = {interpreter, "-m", "g3ar", "report"};
  command.insert(command.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (std::string& part : command) argv.push_back(part.data());
  argv.push_back(nullptr);
  std::fflush(stdout);
  const pid_t child = fork();
  G3AR_CHECK_ARG(child >= 0, "report: cannot start {}", interpreter);
  if (child == 0) {
    execvp(argv[0], argv.data());
    _exit(127);
  }
  int status = 0;
  waitpid(child, &status, 0);
  const int code = WIFEXITED(status) ? WEXITSTATUS(status) : 1;
  G3AR_CHECK_ARG(code != 127, "report: {} was not found; the report is drawn by the Python package (pip install g3ar "
                              "matplotlib) and G3AR_REPORT_PYTHON names its interpreter", interpreter);
  return code;
}

}  // namespace g3ar
