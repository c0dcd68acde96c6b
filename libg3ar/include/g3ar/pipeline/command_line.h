// The `g3ar` command (docs/pipeline.md, "Command line"), as a library function so that the native
// executable and `python -m g3ar` run the same code:
//   g3ar synth  --preset tiny|small|city|large [--seed N] --out DATASET
//   g3ar run    DATASET --workspace WS [--backbone classical|simulated|torchscript:FILE] [--preset NAME]
//   g3ar graph | chunk | infer [--chunks 3,7-9] | merge   WS
//   g3ar export WS --format colmap-text|colmap-binary|ply|nerfstudio --out PATH
//   g3ar eval   WS --gt DATASET/gt
//   g3ar report WS
//   g3ar info   [WS]
// Errors are one line on stderr ("g3ar: error: ...") with exit code 1 (2 for a usage error);
// Ctrl-C during inference stops after the running chunks (exit code 130; rerun to resume).
#pragma once

#include <atomic>
#include <functional>
#include <string>
#include <vector>

#include "g3ar/backbone/backbone.h"
#include "g3ar/backbone/backbone_registry.h"
#include "g3ar/backbone/inference_executor.h"
#include "g3ar/graph/graph_executor.h"

namespace g3ar {

struct CommandLineHooks {
  // Backbones for a spec the library does not build (python:MODULE.CLASS): one per worker,
  // kept alive by the caller. Empty: such specs are an error.
  std::function<std::vector<Backbone*>(const std::string& spec, size_t workers)> make_backbones;
  // Writes the HTML report for `report`'s arguments and returns an exit code. Empty: the native
  // command runs `PYTHON -m g3ar report ...`, since the figures are drawn with matplotlib;
  // PYTHON is $G3AR_REPORT_PYTHON, else report_python, else python3.
  std::function<int(const std::vector<std::string>& args)> report;
  // The graph executor of `--executor NAME` other than local (ray: Python's RayGraphExecutor) for
  // a workspace, with --ray-address ADDRESS (may be empty); kept alive by the caller. Empty: such
  // executors are an error.
  std::function<GraphExecutor*(const std::string& name, const std::string& workspace, const std::string& address)>
      make_graph_executor;
  // The inference executor of `--executor NAME` (ray: Python's RayInferenceExecutor) for a
  // workspace whose chunks `backbone` predicts (its workers build it; a python: spec there, not
  // in this process); kept alive by the caller. Empty: such executors are an error.
  std::function<InferenceExecutor*(const std::string& name, const std::string& workspace, const std::string& address,
                                   const BackboneStageOptions& backbone)>
      make_inference_executor;
  std::string report_python;
  std::string program = "g3ar";  // the name usage lines show
};

// `args` excludes the program name. Returns the exit code; never throws.
int RunCommandLine(const std::vector<std::string>& args, const CommandLineHooks& hooks = {});

// While it lives, Ctrl-C (SIGINT) sets flag() instead of ending the process (a second Ctrl-C
// does); the previous handler comes back when it ends. Give flag() to Pipeline::SetCancelFlag.
class InterruptScope {
 public:
  InterruptScope();
  ~InterruptScope();
  InterruptScope(const InterruptScope&) = delete;
  InterruptScope& operator=(const InterruptScope&) = delete;
  const std::atomic<bool>* flag() const;

 private:
  void (*previous_)(int) = nullptr;
};

// "3,7-9" -> {3, 7, 8, 9}; throws std::invalid_argument naming the bad part.
std::vector<uint32_t> ParseChunkList(const std::string& text);

}  // namespace g3ar
