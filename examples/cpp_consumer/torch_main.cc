// Links the installed g3ar::g3ar_torch and asks the TorchScript backbone for a file that is not
// there: g3ar's own error comes back (libtorch loaded, the contract's loader reached).
#include <cstdio>
#include <stdexcept>
#include <string>

#include <g3ar/torch/torchscript_backbone.h>

int main() {
  g3ar::TorchScriptBackboneOptions options;
  options.model_path = "/nonexistent/model.pt";
  try {
    g3ar::TorchScriptBackbone backbone(options);
  } catch (const std::exception& error) {
    const bool named = std::string(error.what()).find("/nonexistent/model.pt") != std::string::npos;
    std::printf("torch consumer: %s\ntorch consumer: %s\n", error.what(), named ? "ok" : "FAILED");
    return named ? 0 : 1;
  }
  std::printf("torch consumer: FAILED (no error for a missing model)\n");
  return 1;
}
