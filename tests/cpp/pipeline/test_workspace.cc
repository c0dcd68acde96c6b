// The workspace's records and lock: a torn or empty record reads as missing (the stage runs
// again) instead of stopping every later run, the lock is a real flock other processes see, and
// taking it clears the temporary files killed writers left.
#include <fcntl.h>
#include <sys/file.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fstream>
#include <string>

#include <catch2/catch.hpp>

#include "g3ar/core/binary_io.h"
#include "g3ar/pipeline/pipeline.h"
#include "g3ar/pipeline/workspace.h"
#include "test_utils.h"

using namespace g3ar;
using g3ar::testing::FreshTempDir;
namespace fs = std::filesystem;

namespace {

void Truncate(const fs::path& path, size_t keep) {
  fs::resize_file(path, keep);
  REQUIRE(fs::file_size(path) == keep);
}

// Whether another process can take the flock of `path` now (a child that only makes system calls).
bool OtherProcessCanLock(const fs::path& path) {
  const pid_t child = fork();
  REQUIRE(child >= 0);
  if (child == 0) {
    const int fd = ::open(path.c_str(), O_RDWR);
    if (fd < 0) _exit(2);
    _exit(::flock(fd, LOCK_EX | LOCK_NB) == 0 ? 0 : 3);
  }
  int status = 0;
  REQUIRE(waitpid(child, &status, 0) == child);
  REQUIRE(WIFEXITED(status));
  REQUIRE(WEXITSTATUS(status) != 2);
  return WEXITSTATUS(status) == 0;
}

}  // namespace

TEST_CASE("an empty or torn stage record reads as missing, so the stage runs again") {
  const Workspace ws(FreshTempDir("ws_torn_record"));
  fs::create_directories(ws.StageFolder(Stage::kInfer));
  ws.WriteRecord(Stage::kInfer, {"00000000000000ab", 1.5, 100, "2026-12-24T00:00:00Z"});
  const fs::path record = ws.StageFolder(Stage::kInfer) / "stage.json";
  REQUIRE(ws.ReadRecord(Stage::kInfer)->fingerprint == "00000000000000ab");
  REQUIRE(ws.HasResult(Stage::kInfer, "00000000000000ab", {}));
  Truncate(record, 0);  // what a full disk left under an older g3ar
  REQUIRE_FALSE(ws.ReadRecord(Stage::kInfer).has_value());
  REQUIRE_FALSE(ws.HasResult(Stage::kInfer, "00000000000000ab", {}));
  WriteTextFile(record, "[1, 2]\n");  // JSON, but not a record
  REQUIRE_FALSE(ws.ReadRecord(Stage::kInfer).has_value());
  ws.WriteRecord(Stage::kInfer, {"00000000000000cd", 2.0, 100, "2026-12-24T00:00:01Z"});  // the rerun's
  REQUIRE(ws.ReadRecord(Stage::kInfer)->fingerprint == "00000000000000cd");
}

TEST_CASE("a torn prediction sidecar makes its chunk missing, not the workspace unreadable") {
  const Workspace ws(FreshTempDir("ws_torn_sidecar"));
  fs::create_directories(ws.StageFolder(Stage::kInfer));
  for (chunk_t chunk : {0u, 1u}) {
    WriteTextFile(ws.PredictionPath(chunk), "prediction bytes");
    PredictionRecord record;
    record.fingerprint = "f1";
    record.backbone = "classical";
    record.registered = {1, 2, 3};
    ws.WritePredictionRecord(chunk, record);
  }
  REQUIRE(ws.PredictedChunks("f1") == std::vector<chunk_t>{0, 1});
  fs::path sidecar = ws.PredictionPath(1);
  sidecar.replace_extension(".json");
  Truncate(sidecar, fs::file_size(sidecar) / 2);
  REQUIRE_FALSE(ws.ReadPredictionRecord(1).has_value());
  REQUIRE(ws.PredictedChunks("f1") == std::vector<chunk_t>{0});
}

// Found by tests/fuzz (fuzz_workspace_records): valid JSON whose fields have other types escaped
// the readers as nlohmann::json::type_error, which no caller expects.
TEST_CASE("a record whose fields have other types reads as missing, and workspace.json says it is damaged") {
  const Workspace ws(FreshTempDir("ws_typed_records"));
  fs::create_directories(ws.StageFolder(Stage::kInfer));
  WriteTextFile(ws.StageFolder(Stage::kInfer) / "stage.json", R"({"fingerprint": 7, "seconds": "long"})");
  REQUIRE_FALSE(ws.ReadRecord(Stage::kInfer).has_value());
  WriteTextFile(ws.PredictionPath(0), "prediction bytes");
  WriteTextFile(ws.PredictionRecordPath(0), R"({"fingerprint": "f1", "registered": 5})");
  REQUIRE_FALSE(ws.ReadPredictionRecord(0).has_value());
  REQUIRE(ws.PredictedChunks("f1").empty());
  // Numbers out of their field's range (3.3e30 for an int was a float-to-int overflow, found by
  // the fuzzer under UBSan), fractions and negative ids are damage too.
  for (const char* sidecar : {R"({"fingerprint": "f1", "attempts": 3.3e30})", R"({"fingerprint": "f1", "attempts": 1.5})",
                              R"({"fingerprint": "f1", "registered": [1, -1]})", R"({"fingerprint": "f1", "seconds": "1"})",
                              R"({"fingerprint": "f1", "device": -2})"}) {
    WriteTextFile(ws.PredictionRecordPath(0), sidecar);
    REQUIRE_FALSE(ws.ReadPredictionRecord(0).has_value());
  }
  WriteTextFile(ws.PredictionRecordPath(0), R"({"fingerprint": "f1", "attempts": 2, "registered": [1, 2]})");
  REQUIRE(ws.ReadPredictionRecord(0)->registered == std::vector<image_t>{1, 2});
  REQUIRE(ws.ReadPredictionRecord(0)->attempts == 2);
  WriteTextFile(ws.RescuePlanPath(), R"({"fingerprint": "f1", "chunks": [{"chunk": 1e30, "core_images": [0],
                                           "members": [0]}]})");
  REQUIRE_FALSE(ws.ReadRescuePlan("f1").has_value());
  for (const char* settings : {R"({"format": 5})", R"([1, 2])", R"({"format": "g3ar-workspace 1", "dataset": 3})"}) {
    WriteTextFile(ws.SettingsPath(), settings);
    REQUIRE_THROWS_AS(Pipeline::Open(ws.root()), std::invalid_argument);
  }
}

TEST_CASE("the workspace lock is a flock other processes see, shared within the process and released with it") {
  const fs::path root = FreshTempDir("ws_lock");
  const fs::path path = WorkspaceLock::PathFor(root);
  std::shared_ptr<WorkspaceLock> lock = WorkspaceLock::Acquire(root);
  REQUIRE(lock != nullptr);
  REQUIRE(WorkspaceLock::Acquire(root) == lock);  // a second Pipeline of this process
  std::ifstream note(path);
  std::string holder;
  std::getline(note, holder);
  REQUIRE(holder.rfind("pid " + std::to_string(::getpid()) + " on ", 0) == 0);
  REQUIRE_FALSE(OtherProcessCanLock(path));
  lock.reset();
  REQUIRE(OtherProcessCanLock(path));
  REQUIRE(WorkspaceLock::Acquire(root) != nullptr);  // taken again after the release
}

// `g3ar run DATASET --workspace ws` with ws not made yet: the command line takes the lock by the
// relative name before the folder exists, the pipeline by its absolute path; both are one lock.
TEST_CASE("the workspace lock of a folder not made yet is one lock under its relative and absolute names") {
  const fs::path parent = FreshTempDir("ws_lock_relative");
  const fs::path previous = fs::current_path();
  fs::current_path(parent);
  std::shared_ptr<WorkspaceLock> by_relative = WorkspaceLock::Acquire("fresh/ws");
  std::shared_ptr<WorkspaceLock> by_absolute;
  std::shared_ptr<WorkspaceLock> by_dotted;
  try {
    by_absolute = WorkspaceLock::Acquire(parent / "fresh" / "ws");
    by_dotted = WorkspaceLock::Acquire("fresh/./ws/../ws/");
  } catch (...) {
    fs::current_path(previous);
    throw;
  }
  fs::current_path(previous);
  REQUIRE(by_relative != nullptr);
  REQUIRE(by_absolute == by_relative);
  REQUIRE(by_dotted == by_relative);
  REQUIRE(fs::is_regular_file(WorkspaceLock::PathFor(parent / "fresh" / "ws")));
}

TEST_CASE("taking the workspace lock removes the temporary files of writers that are gone, not of live ones") {
  const fs::path root = FreshTempDir("ws_lock_temporaries");
  fs::create_directories(root / "features" / "sift");
  // pid_max is at most 2^22 on Linux: no process has pid 4194305.
  const fs::path stale = root / "features" / "sift" / "a.jpg.g3f.g3ar-tmp-4194305-0";
  const fs::path live = root / ("summary.json.g3ar-tmp-" + std::to_string(::getppid()) + "-0");
  const fs::path kept = root / "features" / "sift" / "a.jpg.g3f";
  for (const fs::path& file : {stale, live, kept}) WriteTextFile(file, "x");
  const std::shared_ptr<WorkspaceLock> lock = WorkspaceLock::Acquire(root);
  REQUIRE(lock->removed_temporaries() == 1);
  REQUIRE_FALSE(fs::exists(stale));
  REQUIRE(fs::exists(live));
  REQUIRE(fs::exists(kept));
}
