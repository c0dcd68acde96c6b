// Pipeline options JSON (`--options FILE`, workspace.json's "options").
#include <string>

#include "fuzz_common.h"
#include "g3ar/pipeline/pipeline_options.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace g3ar;
  const std::string text(reinterpret_cast<const char*>(data), size);
  fuzz::ExpectCleanOutcome([&] { PipelineOptions::FromJson(text).Check(); });
  return 0;
}
