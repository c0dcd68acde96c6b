// The g3ar command's parser and subcommands (CLI11 is included here only: it is slow to compile).
#include "g3ar/pipeline/command_line.h"

#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <fstream>

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "g3ar/core/error.h"
#include "g3ar/core/logging.h"
#include "g3ar/core/threading.h"
#include "g3ar/pipeline/pipeline.h"
#include "g3ar/synth/survey.h"

namespace g3ar {
namespace fs = std::filesystem;
namespace {

constexpr const char* kVersion = "0.1.0";

std::string Bytes(size_t bytes) {
  if (bytes >= (size_t{1} << 30)) return fmt::format("{:.2f} GiB", bytes / double(size_t{1} << 30));
  return fmt::format("{:.0f} MiB", bytes / double(size_t{1} << 20));
}

// Options every pipeline command shares.
struct CommonFlags {
  bool quiet = false;
  bool verbose = false;
  int threads = 0;  // 0: leave the options' value
};

void ApplyLogging(const CommonFlags& flags) {
  if (flags.quiet) SetLogLevel(LogLevel::kWarning);
  if (flags.verbose) SetLogLevel(LogLevel::kDebug);
}

void AddCommonFlags(CLI::App* command, CommonFlags* flags) {
  command->add_flag("-q,--quiet", flags->quiet, "only warnings and errors; no progress bars");
  command->add_flag("-v,--verbose", flags->verbose, "debug messages");
  command->add_option("--threads", flags->threads, "CPU threads (default: all cores)")->check(CLI::PositiveNumber);
}

// Backbones from the hooks for specs the library does not build (Python classes).
void AttachBackbones(Pipeline* pipeline, const CommandLineHooks& hooks) {
  const BackboneStageOptions& backbone = pipeline->options().backbone;
  if (backbone.Kind() != "python") return;
  G3AR_CHECK_ARG(static_cast<bool>(hooks.make_backbones),
                 "backbone '{}': Python backbones run from `python -m g3ar` (this is the native g3ar)", backbone.spec);
  const size_t workers = backbone.num_workers == -1 ? 1 : static_cast<size_t>(backbone.num_workers);
  pipeline->UseBackbones(hooks.make_backbones(backbone.spec, workers));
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
  if (result.chamfer) std::printf(", Chamfer-L1 %.4g", result.chamfer->chamfer_l1);
  std::printf("\n");
}

void PrintSummary(const Pipeline& pipeline, const MergeResult* merge, double seconds) {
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

std::atomic<bool> g_interrupted{false};

void OnInterrupt(int) {
  g_interrupted.store(true);
  std::signal(SIGINT, SIG_DFL);  // a second Ctrl-C ends the process at once
}

}  // namespace

InterruptScope::InterruptScope() {
  g_interrupted.store(false);
  previous_ = std::signal(SIGINT, &OnInterrupt);
}

InterruptScope::~InterruptScope() { std::signal(SIGINT, previous_); }

const std::atomic<bool>* InterruptScope::flag() const { return &g_interrupted; }

std::vector<uint32_t> ParseChunkList(const std::string& text) {
  std::vector<uint32_t> chunks;
  std::stringstream parts(text);
  std::string part;
  while (std::getline(parts, part, ',')) {
    G3AR_CHECK_ARG(!part.empty(), "chunk list '{}': empty entry", text);
    const size_t dash = part.find('-');
    try {
      size_t used = 0;
      if (dash == std::string::npos) {
        const unsigned long value = std::stoul(part, &used);
        G3AR_CHECK_ARG(used == part.size(), "chunk list '{}': '{}' is not a chunk id", text, part);
        chunks.push_back(static_cast<uint32_t>(value));
      } else {
        size_t used_last = 0;
        const unsigned long first = std::stoul(part.substr(0, dash), &used);
        const unsigned long last = std::stoul(part.substr(dash + 1), &used_last);
        G3AR_CHECK_ARG(used == dash && used_last == part.size() - dash - 1 && first <= last,
                       "chunk list '{}': '{}' is not a range FIRST-LAST", text, part);
        for (unsigned long id = first; id <= last; ++id) chunks.push_back(static_cast<uint32_t>(id));
      }
    } catch (const std::logic_error& error) {
      if (dynamic_cast<const std::invalid_argument*>(&error) && std::string(error.what()).rfind("chunk list", 0) == 0) {
        throw;
      }
      G3AR_CHECK_ARG(false, "chunk list '{}': '{}' is not a chunk id or range", text, part);
    }
  }
  G3AR_CHECK_ARG(!chunks.empty(), "chunk list '{}' names no chunk", text);
  return chunks;
}

int RunCommandLine(const std::vector<std::string>& args, const CommandLineHooks& hooks) {
  CLI::App app{"g3ar: register thousands of aerial images from several flights into one frame", hooks.program};
  app.require_subcommand(1);
  app.set_version_flag("--version", kVersion);
  CommonFlags common;

  // synth
  std::string synth_preset;
  uint64_t synth_seed = 0;
  fs::path synth_out;
  DatasetWriteOptions write;
  CLI::App* synth = app.add_subcommand("synth", "render a synthetic multi-flight survey with ground truth");
  synth->add_option("--preset", synth_preset, "tiny | small | city | large")->required();
  synth->add_option("--seed", synth_seed, "scene and flight seed");
  synth->add_option("--out", synth_out, "dataset folder to write")->required();
  synth->add_flag("--depth", write.depth_maps, "also write ground-truth depth maps");
  synth->add_option("--jpeg-quality", write.jpeg_quality, "JPEG quality (1-100)");
  synth->add_option("--point-spacing", write.point_spacing, "metres between ground-truth surface samples");
  AddCommonFlags(synth, &common);

  // run
  fs::path dataset, workspace;
  std::string backbone, preset = "paper", from, options_file, gt;
  int workers = 0;
  bool no_export = false;
  CLI::App* run = app.add_subcommand("run", "images to a registered reconstruction: every stage, reusing valid ones");
  run->add_option("dataset", dataset, "DATASET (images/, optional metadata.csv and gt/)")
      ->required()
      ->check(CLI::ExistingDirectory);
  run->add_option("--workspace,-w", workspace, "workspace folder (created)")->required();
  run->add_option("--backbone", backbone,
                  "classical | simulated[:vggt|pi3|da3|exact] | torchscript:FILE | python:MODULE.CLASS "
                  "(default: the options', classical)");
  run->add_option("--preset", preset, "fast | paper | wide-retrieval (default: the workspace's options, else paper)");
  run->add_option("--options", options_file, "a JSON file of pipeline options (fields it omits come from --preset, else the defaults)")
      ->check(CLI::ExistingFile);
  run->add_option("--from", from, "redo this stage and those after it: images | graph | chunk | infer | merge");
  run->add_option("--workers", workers, "chunks predicted at once (default: one per core for classical)")
      ->check(CLI::PositiveNumber);
  run->add_option("--gt", gt, "ground truth to evaluate against (default: DATASET/gt when it exists)");
  run->add_flag("--no-export", no_export, "skip the default exports (exports/colmap, points.ply, transforms.json)");
  AddCommonFlags(run, &common);

  // single stages
  std::string chunk_list;
  bool redo = false;
  std::map<std::string, CLI::App*> stages;
  for (const auto& [name, help] : std::vector<std::pair<std::string, std::string>>{
           {"graph", "build the proximity graph (features, retrieval, verification)"},
           {"chunk", "partition the graph into chunks"},
           {"infer", "predict chunks with the workspace's backbone"},
           {"merge", "align the predicted chunks into one frame"}}) {
    CLI::App* command = app.add_subcommand(name, help);
    command->add_option("workspace", workspace, "workspace folder")->required()->check(CLI::ExistingDirectory);
    command->add_flag("--redo", redo, "redo the stage even when its result is valid (and forget those after it)");
    AddCommonFlags(command, &common);
    stages[name] = command;
  }
  stages["infer"]->add_option("--chunks", chunk_list, "chunk ids, e.g. 3,7-9 (default: all missing)");
  stages["infer"]->add_option("--workers", workers, "chunks predicted at once")->check(CLI::PositiveNumber);

  // export
  std::string format;
  fs::path out;
  int component = -1;
  PointExportOptions points;
  CLI::App* exporter = app.add_subcommand("export", "write the reconstruction in another format");
  exporter->add_option("workspace", workspace, "workspace folder")->required()->check(CLI::ExistingDirectory);
  exporter->add_option("--format", format, "colmap-text | colmap-binary | ply | nerfstudio")->required();
  exporter->add_option("--out", out, "a folder (COLMAP) or a file (PLY, transforms.json)")->required();
  exporter->add_option("--component", component, "component to export (default: the largest)");
  exporter->add_option("--min-confidence", points.min_confidence, "ply: normalised confidence a point needs");
  exporter->add_option("--voxel", points.voxel_size, "ply: voxel size for downsampling (world units)");
  AddCommonFlags(exporter, &common);

  // eval
  CLI::App* eval = app.add_subcommand("eval", "compare the reconstruction with ground truth");
  eval->add_option("workspace", workspace, "workspace folder")->required()->check(CLI::ExistingDirectory);
  eval->add_option("--gt", gt, "ground-truth folder (COLMAP text model, optional points.ply)")
      ->required()
      ->check(CLI::ExistingDirectory);
  AddCommonFlags(eval, &common);

  // report
  std::vector<std::string> report_args;
  CLI::App* report = app.add_subcommand("report", "write WS/report/index.html with figures (matplotlib)");
  report->allow_extras();
  report->add_option("workspace", workspace, "workspace folder")->required()->check(CLI::ExistingDirectory);

  // info
  CLI::App* info = app.add_subcommand("info", "version, presets and backbones; a workspace's stages");
  info->add_option("workspace", workspace, "workspace folder (optional)");

  std::string known;
  bool is_command = false;
  for (const CLI::App* command : app.get_subcommands([](const CLI::App*) { return true; })) {
    known += (known.empty() ? "" : " | ") + command->get_name();
    is_command |= !args.empty() && args[0] == command->get_name();
  }
  if (!args.empty() && !args[0].empty() && args[0][0] != '-' && !is_command) {
    std::fprintf(stderr, "%s: error: unknown command '%s' (%s)\n", hooks.program.c_str(), args[0].c_str(),
                 known.c_str());
    return 2;
  }
  std::vector<const char*> argv = {hooks.program.c_str()};
  for (const std::string& arg : args) argv.push_back(arg.c_str());
  try {
    app.parse(static_cast<int>(argv.size()), argv.data());
  } catch (const CLI::ParseError& error) {
    if (error.get_exit_code() == 0) return app.exit(error);  // --help, --version
    std::fprintf(stderr, "%s: error: %s (see %s --help)\n", hooks.program.c_str(), error.what(),
                 hooks.program.c_str());
    return 2;
  }

  try {
    ApplyLogging(common);
    const auto start = std::chrono::steady_clock::now();
    const auto seconds = [&] {
      return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    };
    if (synth->parsed()) {
      if (common.threads > 0) write.num_threads = common.threads;
      return Synth(synth_preset, synth_seed, synth_out, write);
    }
    if (info->parsed()) return Info(workspace);
    if (report->parsed()) {
      std::vector<std::string> forwarded = {workspace.string()};
      for (const std::string& extra : report->remaining()) forwarded.push_back(extra);
      return RunReport(forwarded, hooks);
    }

    const auto apply_flags = [&](PipelineOptions* options) {
      if (common.threads > 0) options->num_threads = common.threads;
      if (workers > 0) options->backbone.num_workers = workers;
    };
    if (run->parsed()) {
      // Options: --options FILE (over --preset when given, else over the defaults), else
      // --preset, else the workspace's own (a rerun keeps them), else the paper preset;
      // --backbone overrides the spec.
      PipelineOptions options;
      if (!options_file.empty()) {
        std::ifstream in(options_file);
        std::stringstream text;
        text << in.rdbuf();
        options = PipelineOptions::FromJson(
            text.str(), run->count("--preset") ? PipelineOptions::Preset(preset) : PipelineOptions());
      } else if (run->count("--preset") == 0 && fs::exists(workspace / "workspace.json")) {
        options = Pipeline::Open(workspace).options();
      } else {
        options = PipelineOptions::Preset(preset);
      }
      if (!backbone.empty()) options.backbone.spec = backbone;
      apply_flags(&options);
      options.Check();
      Pipeline pipeline(workspace, dataset, options);
      AttachBackbones(&pipeline, hooks);
      InterruptScope interrupt;
      pipeline.SetCancelFlag(interrupt.flag());
      pipeline.Run(from.empty() ? std::nullopt : std::optional<Stage>(StageFromName(from)));
      if (pipeline.Cancelled()) {
        pipeline.WriteSummary();
        std::fprintf(stderr, "g3ar: interrupted; predictions made so far are kept, rerun the command to resume\n");
        return 130;
      }
      const MergeResult& merge = pipeline.Merge();
      std::vector<std::string> outputs;
      if (!no_export && !merge.reconstruction.components.empty()) {
        const fs::path exports = pipeline.workspace().ExportsFolder();
        outputs.push_back(pipeline.Export(ExportFormat::kColmapText, exports / "colmap").string() + " (COLMAP text)");
        outputs.push_back(pipeline.Export(ExportFormat::kPly, exports / "points.ply").string());
        outputs.push_back(pipeline.Export(ExportFormat::kNerfstudio, exports / "transforms.json").string());
      }
      std::optional<EvaluationResult> evaluation;
      const fs::path gt_folder = gt.empty() ? dataset / "gt" : fs::path(gt);
      if (fs::exists(gt_folder / "images.txt")) evaluation = pipeline.Evaluate(gt_folder);
      pipeline.WriteSummary();
      std::printf("g3ar run: %s -> %s (backbone %s, preset %s)\n", dataset.c_str(), workspace.c_str(),
                  options.backbone.spec.c_str(), options.preset.c_str());
      PrintSummary(pipeline, &merge, seconds());
      if (evaluation) PrintEvaluation(*evaluation);
      outputs.push_back((pipeline.workspace().root() / "summary.json").string());
      if (evaluation) outputs.push_back((pipeline.workspace().EvalFolder() / "metrics.json").string());
      std::printf("outputs: %s\n", fmt::format("{}", fmt::join(outputs, ", ")).c_str());
      return 0;
    }

    Pipeline pipeline = Pipeline::Open(workspace);
    if (common.threads > 0 || workers > 0) {
      PipelineOptions options = pipeline.options();
      apply_flags(&options);
      pipeline = Pipeline(workspace, pipeline.dataset(), options);
    }
    for (const auto& [name, command] : stages) {
      if (!command->parsed()) continue;
      const Stage stage = StageFromName(name);
      if (redo) pipeline.Forget(stage);
      switch (stage) {
        case Stage::kGraph: {
          const GraphBuildResult& graph = pipeline.Graph();
          std::printf("graph: %zu images, %zu edges, %zu components\n", pipeline.Images().NumImages(),
                      graph.graph.NumEdges(), graph.stats.components);
          break;
        }
        case Stage::kChunks: {
          const ChunkPlan& plan = pipeline.Plan();
          std::printf("chunk: %zu chunks for %zu images\n", plan.chunks.size(), plan.num_images);
          break;
        }
        case Stage::kInfer: {
          AttachBackbones(&pipeline, hooks);
          InterruptScope interrupt;
          pipeline.SetCancelFlag(interrupt.flag());
          const InferenceSummary summary =
              pipeline.Infer(chunk_list.empty() ? std::vector<chunk_t>() : ParseChunkList(chunk_list));
          PrintInference(summary);
          if (pipeline.Cancelled()) {
            std::fprintf(stderr, "g3ar: interrupted; predictions made so far are kept, rerun to resume\n");
            return 130;
          }
          if (!summary.failed.empty()) return 1;
          break;
        }
        case Stage::kMerge:
          pipeline.Merge();
          break;
        case Stage::kImages:
          break;
      }
      pipeline.WriteSummary();
      PrintSummary(pipeline, stage == Stage::kMerge ? &pipeline.Merge() : nullptr, seconds());
      return 0;
    }
    if (exporter->parsed()) {
      const fs::path written =
          pipeline.Export(ExportFormatFromName(format), out,
                          component >= 0 ? std::optional<uint32_t>(component) : std::nullopt, points);
      std::printf("export: %s -> %s\n", format.c_str(), written.c_str());
      return 0;
    }
    if (eval->parsed()) {
      PrintEvaluation(pipeline.Evaluate(gt));
      std::printf("metrics: %s\n", (pipeline.workspace().EvalFolder() / "metrics.json").c_str());
      return 0;
    }
  } catch (const std::exception& error) {
    // One line: a Python exception's text carries its traceback after the first line.
    std::string message = error.what();
    message = message.substr(0, message.find('\n'));
    std::fflush(stdout);
    std::fprintf(stderr, "%s: error: %s\n", hooks.program.c_str(), message.c_str());
    return 1;
  }
  return 2;
}

}  // namespace g3ar
