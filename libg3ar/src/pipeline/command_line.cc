// The g3ar command's parser and subcommands (CLI11 is included here only: it is slow to compile).
#include "g3ar/pipeline/command_line.h"

#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <fstream>
#include <map>

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "g3ar/core/binary_io.h"
#include "g3ar/core/error.h"
#include "g3ar/core/logging.h"
#include "g3ar/core/threading.h"
#include "g3ar/pipeline/pipeline.h"
#include "g3ar/pipeline/thread_limit.h"
#include "g3ar/synth/survey.h"
#include "commands.h"
#include "g3ar/core/stopwatch.h"

namespace g3ar {
namespace fs = std::filesystem;
namespace {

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

void AddLogFlags(CLI::App* command, CommonFlags* flags) {
  command->add_flag("-q,--quiet", flags->quiet, "only warnings and errors; no progress bars");
  command->add_flag("-v,--verbose", flags->verbose, "debug messages");
}

void AddCommonFlags(CLI::App* command, CommonFlags* flags) {
  AddLogFlags(command, flags);
  command->add_option("--threads", flags->threads, "CPU threads (default: all cores)")->check(CLI::Range(1, 1 << 20));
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

// Chunk ids are 32-bit; a plan of a million images holds ~15,000 chunks.
constexpr unsigned long kMaxChunkId = 0xFFFFFFFFul;
constexpr unsigned long kMaxChunkRange = 1000000ul;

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
        G3AR_CHECK_ARG(value < kMaxChunkId, "chunk list '{}': chunk id {} is out of range", text, part);
        chunks.push_back(static_cast<uint32_t>(value));
      } else {
        size_t used_last = 0;
        const unsigned long first = std::stoul(part.substr(0, dash), &used);
        const unsigned long last = std::stoul(part.substr(dash + 1), &used_last);
        G3AR_CHECK_ARG(used == dash && used_last == part.size() - dash - 1 && first <= last,
                       "chunk list '{}': '{}' is not a range FIRST-LAST", text, part);
        G3AR_CHECK_ARG(last < kMaxChunkId && last - first < kMaxChunkRange,
                       "chunk list '{}': range {} is out of range (ids below {}, at most {} per range)", text, part,
                       kMaxChunkId, kMaxChunkRange);
        for (unsigned long id = first; id <= last; ++id) chunks.push_back(static_cast<uint32_t>(id));
      }
    } catch (const std::logic_error& error) {
      if (dynamic_cast<const std::invalid_argument*>(&error) && std::string(error.what()).rfind("chunk list", 0) == 0) {
        throw;
      }
      G3AR_THROW_ARG("chunk list '{}': '{}' is not a chunk id or range", text, part);
    }
  }
  G3AR_CHECK_ARG(!chunks.empty(), "chunk list '{}' names no chunk", text);
  return chunks;
}

namespace {

// Every subcommand's values, as the parser fills them.
struct Arguments {
  CommonFlags common;
  // synth
  std::string synth_preset;
  uint64_t synth_seed = 0;
  fs::path synth_out;
  DatasetWriteOptions write;
  // run, the single stages, export, eval, report, info
  fs::path dataset, workspace;
  std::string backbone, preset = "paper", from, until, options_file, gt, refine, matcher, matcher_device;
  bool matcher_turned = false;
  int workers = 0;
  bool no_export = false;
  std::string chunk_list;
  bool redo = false;
  std::string executor = "local", ray_address;  // run, graph, infer: --executor, --ray-address
  std::string graph_shard;    // graph --shard I/N
  bool graph_gather = false;  // graph --gather
  std::string format, crs;
  fs::path out;
  int component = -1;
  PointExportOptions points;
  // The subcommands.
  CLI::App* synth = nullptr;
  CLI::App* run = nullptr;
  std::map<std::string, CLI::App*> stages;
  CLI::App* exporter = nullptr;
  CLI::App* eval = nullptr;
  CLI::App* report = nullptr;
  CLI::App* info = nullptr;
};

void AddSynthCommand(CLI::App* app, Arguments* a) {
  a->synth = app->add_subcommand("synth", "render a synthetic multi-flight survey with ground truth");
  a->synth->add_option("--preset", a->synth_preset, "tiny | small | city | large | xlarge")->required();
  a->synth->add_option("--seed", a->synth_seed, "scene and flight seed");
  a->synth->add_option("--out", a->synth_out, "dataset folder to write")->required();
  a->synth->add_flag("--depth", a->write.depth_maps, "also write ground-truth depth maps");
  a->synth->add_option("--jpeg-quality", a->write.jpeg_quality, "JPEG quality (1-100)");
  a->synth->add_option("--point-spacing", a->write.point_spacing, "metres between ground-truth surface samples");
  AddCommonFlags(a->synth, &a->common);
}

void AddExecutorOptions(CLI::App* command, Arguments* a) {
  command->add_option("--executor", a->executor, "where the graph stage's tasks and chunk inference run: local | ray "
                                                 "(from `python -m g3ar`; docs/distributed.md)")
      ->check(CLI::IsMember({"local", "ray"}));
  command->add_option("--ray-address", a->ray_address, "--executor ray: the cluster (ray://HOST:PORT or HOST:PORT; "
                                                       "default: $RAY_ADDRESS, else a local instance)");
}

// The executors of --executor for `pipeline` (none: local), kept alive by the hooks' owner:
// the graph stage's (`graph`) and inference's (`infer`).
void AttachExecutors(const Arguments& a, const CommandLineHooks& hooks, Pipeline* pipeline, bool graph, bool infer) {
  G3AR_CHECK_ARG(a.ray_address.empty() || a.executor == "ray", "--ray-address needs --executor ray");
  if (a.executor == "local") return;
  G3AR_CHECK_ARG(static_cast<bool>(hooks.make_graph_executor) && static_cast<bool>(hooks.make_inference_executor),
                 "--executor {} runs from `python -m g3ar` (this is the native g3ar)", a.executor);
  const std::string workspace = pipeline->workspace().root().string();
  if (graph) pipeline->UseGraphExecutor(hooks.make_graph_executor(a.executor, workspace, a.ray_address));
  if (infer) {
    pipeline->UseInferenceExecutor(
        hooks.make_inference_executor(a.executor, workspace, a.ray_address, pipeline->options().backbone));
  }
}

void AddRunCommand(CLI::App* app, Arguments* a) {
  CLI::App* run = a->run = app->add_subcommand("run", "images to a registered reconstruction: every stage, reusing valid ones");
  run->add_option("dataset", a->dataset, "DATASET (images/, optional metadata.csv and gt/)")
      ->required()
      ->check(CLI::ExistingDirectory);
  run->add_option("--workspace,-w", a->workspace, "workspace folder (created)")->required();
  run->add_option("--backbone", a->backbone,
                  "classical | simulated[:vggt|pi3|da3|exact] | torchscript:FILE | python:MODULE.CLASS "
                  "(default: the options', classical)");
  run->add_option("--matcher", a->matcher,
                  "sift | aliked-lightglue | disk-lightglue | xfeat-lighterglue: the graph's local features (learned "
                  "ones from `python -m g3ar`; default: the options', sift)")
      ->check(CLI::IsMember(KnownMatcherNames()));
  run->add_option("--matcher-device", a->matcher_device, "a learned matcher's device: cpu | cuda | cuda:N");
  run->add_flag("--matcher-turned", a->matcher_turned,
                "a learned matcher sees each photo turned by its heading (metadata yaw) first: for surveys "
                "whose photos turn with the recorded yaw (fixed-wing, drones that turn at each strip)");
  run->add_option("--preset", a->preset, "fast | paper | wide-retrieval (default: the workspace's options, else paper)");
  run->add_option("--options", a->options_file, "a JSON file of pipeline options (fields it omits come from --preset, else the defaults)")
      ->check(CLI::ExistingFile);
  run->add_option("--from", a->from, "redo this stage and those after it: images | graph | chunk | infer | merge");
  AddExecutorOptions(run, a);
  run->add_option("--until", a->until, "stop after this stage (no exports): images | graph | chunk | infer; "
                                       "`--until images` binds a workspace for sharded graph runs")
      ->check(CLI::IsMember({"images", "graph", "chunk", "infer"}));
  run->add_option("--workers", a->workers, "chunks predicted at once (default: one per core for classical)")
      ->check(CLI::Range(1, 1 << 20));
  run->add_option("--gt", a->gt, "ground truth to evaluate against (default: DATASET/gt when it exists)");
  run->add_flag("--no-export", a->no_export, "skip the default exports (exports/colmap, points.ply, transforms.json)");
  run->add_option("--refine", a->refine, "global refinement after the merge: ba (tracks + bundle adjustment) | none "
                                         "(default: the options', ba)")
      ->check(CLI::IsMember({"ba", "none"}));
  AddCommonFlags(run, &a->common);
}

void AddStageCommands(CLI::App* app, Arguments* a) {
  for (const auto& [name, help] : std::vector<std::pair<std::string, std::string>>{
           {"graph", "build the proximity graph (features, retrieval, verification)"},
           {"chunk", "partition the graph into chunks"},
           {"infer", "predict chunks with the workspace's backbone"},
           {"merge", "align the predicted chunks into one frame"}}) {
    CLI::App* command = app->add_subcommand(name, help);
    command->add_option("workspace", a->workspace, "workspace folder")->required()->check(CLI::ExistingDirectory);
    command->add_flag("--redo", a->redo, "redo the stage even when its result is valid (and forget those after it)");
    AddCommonFlags(command, &a->common);
    a->stages[name] = command;
  }
  AddExecutorOptions(a->stages["graph"], a);
  AddExecutorOptions(a->stages["infer"], a);
  CLI::Option* shard = a->stages["graph"]->add_option(
      "--shard", a->graph_shard, "I/N: do shard I's part of the first graph step not complete (batch arrays; "
                                 "docs/distributed.md), then stop");
  CLI::Option* gather = a->stages["graph"]->add_flag(
      "--gather", a->graph_gather, "build the graph from the shards' files; exit 3 while a step still misses shards");
  shard->excludes(gather);
  shard->excludes("--redo");
  a->stages["infer"]->add_option("--chunks", a->chunk_list, "chunk ids, e.g. 3,7-9 (default: all missing)");
  a->stages["infer"]->add_option("--workers", a->workers, "chunks predicted at once")->check(CLI::Range(1, 1 << 20));
}

void AddWorkspaceCommands(CLI::App* app, Arguments* a) {
  a->exporter = app->add_subcommand("export", "write the reconstruction in another format");
  a->exporter->add_option("workspace", a->workspace, "workspace folder")->required()->check(CLI::ExistingDirectory);
  a->exporter->add_option("--format", a->format, "colmap-text | colmap-binary | ply | las | nerfstudio")->required();
  a->exporter->add_option("--out", a->out, "a folder (COLMAP) or a file (PLY, LAS, transforms.json)")->required();
  a->exporter->add_option("--crs", a->crs,
                          "enu (the local frame) | utm (the survey's zone) | EPSG:<code>; default: utm for las, enu "
                          "otherwise");
  a->exporter->add_option("--component", a->component, "component to export (default: the largest)");
  a->exporter->add_option("--min-confidence", a->points.min_confidence, "ply, las: normalised confidence a point needs");
  a->exporter->add_option("--voxel", a->points.voxel_size, "ply, las: voxel size for downsampling (metres when georeferenced)");
  AddCommonFlags(a->exporter, &a->common);

  a->eval = app->add_subcommand("eval", "compare the reconstruction with ground truth");
  a->eval->add_option("workspace", a->workspace, "workspace folder")->required()->check(CLI::ExistingDirectory);
  a->eval->add_option("--gt", a->gt, "ground-truth folder (COLMAP text model, optional points.ply)")
      ->required()
      ->check(CLI::ExistingDirectory);
  a->eval->add_option("--out", a->out, "where the metrics JSON goes (default: WORKSPACE/eval/metrics.json)");
  AddCommonFlags(a->eval, &a->common);

  a->report = app->add_subcommand("report", "write WS/report/index.html with figures (matplotlib)");
  a->report->allow_extras();
  a->report->add_option("workspace", a->workspace, "workspace folder")->required()->check(CLI::ExistingDirectory);
  AddLogFlags(a->report, &a->common);

  a->info = app->add_subcommand("info", "version, presets and backbones; a workspace's stages");
  a->info->add_option("workspace", a->workspace, "workspace folder (optional)");
  AddLogFlags(a->info, &a->common);
}

// --threads and --workers over `options`.
void ApplyFlags(const Arguments& a, PipelineOptions* options) {
  if (a.common.threads > 0) options->num_threads = a.common.threads;
  if (a.workers > 0) options->backbone.num_workers = a.workers;
}

// Options of `g3ar run`: --options FILE (over --preset when given, else over the defaults), else
// --preset, else the workspace's own (a rerun keeps them), else the paper preset; --backbone
// overrides the spec.
PipelineOptions RunOptions(const Arguments& a) {
  PipelineOptions options;
  if (!a.options_file.empty()) {
    options = PipelineOptions::FromJson(ReadTextFile(a.options_file), a.run->count("--preset")
                                                                          ? PipelineOptions::Preset(a.preset)
                                                                          : PipelineOptions());
  } else if (a.run->count("--preset") == 0 && fs::exists(a.workspace / "workspace.json")) {
    options = Pipeline::Open(a.workspace).options();
  } else {
    options = PipelineOptions::Preset(a.preset);
  }
  if (!a.backbone.empty()) options.backbone.spec = a.backbone;
  if (!a.matcher.empty()) options.matcher.name = a.matcher;
  if (!a.matcher_device.empty()) options.matcher.device = a.matcher_device;
  if (a.matcher_turned) options.matcher.turn_images = true;
  if (!a.refine.empty()) options.merge.refine.mode = RefineModeFromName(a.refine);
  ApplyFlags(a, &options);
  options.Check();
  return options;
}

int Run(const Arguments& a, const CommandLineHooks& hooks, std::chrono::steady_clock::time_point start) {
  G3AR_CHECK_ARG(a.gt.empty() || fs::exists(fs::path(a.gt) / "images.txt"),
                 "--gt {}: no ground truth there (a COLMAP text model with images.txt)", a.gt);
  const PipelineOptions options = RunOptions(a);
  // Every option, the backbone included, is checked before any work and before workspace.json
  // keeps it (the constructor checks the rest).
  // (On an executor's workers, not here: the executor's workers build them.)
  std::vector<Backbone*> python_backbones =
      a.executor == "local" ? PythonBackbones(options.backbone, hooks) : std::vector<Backbone*>();
  const auto lock = WorkspaceLock::Acquire(a.workspace);  // for the whole command: no other run interleaves
  Pipeline pipeline(a.workspace, a.dataset, options);
  if (!python_backbones.empty()) pipeline.UseBackbones(std::move(python_backbones));
  AttachExecutors(a, hooks, &pipeline, true, true);
  if (!a.from.empty()) pipeline.Forget(StageFromName(a.from));  // what Run(from) does first
  if (!a.no_export) {  // the default COLMAP text export cannot hold such names: say so before any work
    for (const ImageInfo& image : pipeline.Images().images()) {
      G3AR_CHECK_ARG(image.name.find_first_of(" \t\n\r") == std::string::npos,
                     "image '{}': COLMAP's text model cannot hold a name with white space; rename the file, or "
                     "run with --no-export and export with `g3ar export WS --format colmap-binary`", image.name);
    }
  }
  InterruptScope interrupt;
  pipeline.SetCancelFlag(interrupt.flag());
  if (!a.until.empty()) {
    const Stage until = StageFromName(a.until);
    pipeline.Images();
    if (until >= Stage::kGraph) pipeline.Graph();
    if (until >= Stage::kChunks) pipeline.Plan();
    if (until >= Stage::kInfer) PrintInference(pipeline.Infer());
    pipeline.WriteSummary();
    std::printf("g3ar run: %s -> %s until %s\n", a.dataset.c_str(), a.workspace.c_str(), a.until.c_str());
    PrintSummary(pipeline, nullptr, SecondsSince(start));
    return pipeline.Cancelled() ? 130 : 0;
  }
  pipeline.Run();
  if (pipeline.Cancelled()) {
    pipeline.WriteSummary();
    std::fprintf(stderr, "g3ar: interrupted; predictions made so far are kept, rerun the command to resume\n");
    return 130;
  }
  const MergeResult& merge = pipeline.Merge();
  std::vector<std::string> outputs;
  if (!a.no_export && !merge.reconstruction.components.empty()) {
    const fs::path exports = pipeline.workspace().ExportsFolder();
    outputs.push_back(pipeline.Export(ExportFormat::kColmapText, exports / "colmap").string() + " (COLMAP text)");
    outputs.push_back(pipeline.Export(ExportFormat::kPly, exports / "points.ply").string());
    outputs.push_back(pipeline.Export(ExportFormat::kNerfstudio, exports / "transforms.json").string());
  }
  std::optional<EvaluationResult> evaluation;
  const fs::path gt_folder = a.gt.empty() ? a.dataset / "gt" : fs::path(a.gt);
  if (fs::exists(gt_folder / "images.txt")) evaluation = pipeline.Evaluate(gt_folder);
  pipeline.WriteSummary();
  std::printf("g3ar run: %s -> %s (backbone %s, preset %s)\n", a.dataset.c_str(), a.workspace.c_str(),
              options.backbone.spec.c_str(), options.preset.c_str());
  PrintSummary(pipeline, &merge, SecondsSince(start));
  if (evaluation) PrintEvaluation(*evaluation);
  outputs.push_back((pipeline.workspace().root() / "summary.json").string());
  if (evaluation) outputs.push_back((pipeline.workspace().EvalFolder() / "metrics.json").string());
  std::printf("outputs: %s\n", fmt::format("{}", fmt::join(outputs, ", ")).c_str());
  return 0;
}

// `g3ar graph | chunk | infer | merge WS`.
int RunStage(Stage stage, const Arguments& a, const CommandLineHooks& hooks, Pipeline& pipeline,
             std::chrono::steady_clock::time_point start) {
  if (a.redo && stage == Stage::kInfer && !a.chunk_list.empty()) {
    pipeline.ForgetPredictions(ParseChunkList(a.chunk_list));  // those chunks only, once every id is checked
  } else if (a.redo) {
    pipeline.Forget(stage);
  }
  switch (stage) {
    case Stage::kGraph: {
      const GraphBuildResult* built = nullptr;
      if (a.graph_gather) {
        try {
          built = &pipeline.GatherGraphShards();
        } catch (const GraphShardsPending& pending) {
          std::printf("graph: not complete: %s\n", pending.what());
          return 3;
        }
      }
      const GraphBuildResult& graph = built != nullptr ? *built : pipeline.Graph();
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
      if (a.executor == "local") AttachBackbones(&pipeline, hooks);
      InterruptScope interrupt;
      pipeline.SetCancelFlag(interrupt.flag());
      const InferenceSummary summary =
          pipeline.Infer(a.chunk_list.empty() ? std::vector<chunk_t>() : ParseChunkList(a.chunk_list));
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
  PrintSummary(pipeline, stage == Stage::kMerge ? &pipeline.Merge() : nullptr, SecondsSince(start));
  return 0;
}

// The parsed command; 2 when none ran.
int Dispatch(const Arguments& a, const CommandLineHooks& hooks) {
  ApplyLogging(a.common);
  ApplyThreadLimit(a.common.threads);  // every command, synth included
  const auto start = std::chrono::steady_clock::now();
  if (a.synth->parsed()) {
    DatasetWriteOptions write = a.write;
    if (a.common.threads > 0) write.num_threads = a.common.threads;
    return Synth(a.synth_preset, a.synth_seed, a.synth_out, write);
  }
  if (a.info->parsed()) return Info(a.workspace);
  if (a.report->parsed()) {
    std::vector<std::string> forwarded = {a.workspace.string()};
    if (a.common.quiet) forwarded.push_back("--quiet");  // the report's own process logs as this one
    if (a.common.verbose) forwarded.push_back("--verbose");
    for (const std::string& extra : a.report->remaining()) forwarded.push_back(extra);
    return RunReport(forwarded, hooks);
  }
  if (a.run->parsed()) return Run(a, hooks, start);
  Pipeline pipeline = Pipeline::Open(a.workspace);
  if (!a.graph_shard.empty()) {  // no workspace lock: the shards of a step run at once
    const GraphShard shard = ParseGraphShard(a.graph_shard);  // --threads: the process's limit, set above
    std::printf("%s\n", pipeline.GraphShard(shard).c_str());
    return 0;
  }
  const auto lock = WorkspaceLock::Acquire(a.workspace);  // the stages, export and eval write
  if (a.common.threads > 0 || a.workers > 0) {
    PipelineOptions options = pipeline.options();
    ApplyFlags(a, &options);
    pipeline = Pipeline(a.workspace, pipeline.dataset(), options);
  }
  AttachExecutors(a, hooks, &pipeline, a.stages.at("graph")->parsed(), a.stages.at("infer")->parsed());
  for (const auto& [name, command] : a.stages) {
    if (command->parsed()) return RunStage(StageFromName(name), a, hooks, pipeline, start);
  }
  if (a.exporter->parsed()) {
    const fs::path written =
        pipeline.Export(ExportFormatFromName(a.format), a.out,
                        a.component >= 0 ? std::optional<uint32_t>(a.component) : std::nullopt, a.points, a.crs);
    std::printf("export: %s -> %s\n", a.format.c_str(), written.c_str());
    return 0;
  }
  if (a.eval->parsed()) {
    PrintEvaluation(pipeline.Evaluate(a.gt, a.out));
    const fs::path written = a.out.empty() ? pipeline.workspace().EvalFolder() / "metrics.json" : a.out;
    if (lock != nullptr || !a.out.empty()) std::printf("metrics: %s\n", written.c_str());
    return 0;
  }
  return 2;
}

}  // namespace

int RunCommandLine(const std::vector<std::string>& args, const CommandLineHooks& hooks) {
  CLI::App app{"g3ar: register thousands of aerial images from several flights into one frame", hooks.program};
  app.require_subcommand(1);
  app.set_version_flag("--version", kVersion);
  Arguments parsed;
  AddSynthCommand(&app, &parsed);
  AddRunCommand(&app, &parsed);
  AddStageCommands(&app, &parsed);
  AddWorkspaceCommands(&app, &parsed);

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
    return Dispatch(parsed, hooks);
  } catch (const std::exception& error) {
    // One line: a Python exception's text carries its traceback after the first line.
    std::string message = error.what();
    message = message.substr(0, message.find('\n'));
    std::fflush(stdout);
    std::fprintf(stderr, "%s: error: %s\n", hooks.program.c_str(), message.c_str());
    return 1;
  }
}

}  // namespace g3ar
