// A workspace's JSON records: the same bytes as a stage's stage.json, a prediction's sidecar
// (predictions/chunk_00000.json), the rescue plan (predictions/rescue.json) and workspace.json
// (Pipeline::Open). A damaged record is treated as missing with a warning, or refused clearly.
#include "fuzz_common.h"
#include "g3ar/pipeline/pipeline.h"
#include "g3ar/pipeline/workspace.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace g3ar;
  const std::filesystem::path root = fuzz::ScratchFolder() / "workspace";
  const Workspace workspace(root);
  fuzz::WriteScratch("workspace/graph/stage.json", data, size);
  fuzz::WriteScratch("workspace/predictions/chunk_00000.json", data, size);
  fuzz::WriteScratch("workspace/predictions/rescue.json", data, size);
  fuzz::WriteScratch("workspace/workspace.json", data, size);
  fuzz::ExpectCleanOutcome([&] { workspace.ReadRecord(Stage::kGraph); });
  fuzz::ExpectCleanOutcome([&] { workspace.ReadPredictionRecord(0); });
  fuzz::ExpectCleanOutcome([&] { workspace.PredictedChunks("fingerprint"); });
  fuzz::ExpectCleanOutcome([&] { workspace.ReadRescuePlan("fingerprint"); });
  fuzz::ExpectCleanOutcome([&] { Pipeline::Open(root); });
  return 0;
}
