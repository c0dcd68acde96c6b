// The g3ar command: the library's command line (pipeline/command_line.h), with the TorchScript
// backbone when the build has libtorch.
#include <string>
#include <vector>

#include "g3ar/pipeline/command_line.h"
#ifdef G3AR_CLI_WITH_TORCH
#include "g3ar/torch/torchscript_backbone.h"
#endif

int main(int argc, char** argv) {
#ifdef G3AR_CLI_WITH_TORCH
  g3ar::RegisterTorchScriptBackbone();
#endif
  g3ar::CommandLineHooks hooks;
#ifdef G3AR_REPORT_PYTHON
  hooks.report_python = G3AR_REPORT_PYTHON;  // the build's venv, which has the g3ar package
#endif
  return g3ar::RunCommandLine(std::vector<std::string>(argv + 1, argv + argc), hooks);
}
