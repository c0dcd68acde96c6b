// A workspace folder holds every stage's output (docs/pipeline.md), so a run resumes where
// it stopped and chunk inference can run on other machines:
//   workspace.json                  the dataset and the pipeline options (PipelineOptions JSON)
//   images/manifest.csv             the image collection as read (ids are line order)
//   features/                       per-image features (reused while the image file is unchanged)
//   graph/graph.g3g, matches.g3m    the proximity graph and its inlier matches
//   chunks/plan.g3c                 the chunk plan
//   predictions/chunk_00007.g3p     one prediction per chunk, with chunk_00007.json beside it
//                                   (the inference fingerprint it belongs to, time, device)
//   merge/reconstruction.g3r        the assembled reconstruction; merge/merge.json its report
//   exports/, eval/, report/        what `g3ar export`, `g3ar eval` and `g3ar report` write
//   summary.json                    the last run's stages: time, peak memory, reused or not
//   .g3ar.lock                      the writing process's lock (WorkspaceLock) and its pid
// Each stage folder holds stage.json: the fingerprint of the stage's inputs and options, and the
// time and memory of the run that produced it. A stage whose fingerprint matches is reused.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "g3ar/chunking/chunk.h"
#include "g3ar/core/types.h"

namespace g3ar {

enum class Stage { kImages = 0, kGraph = 1, kChunks = 2, kInfer = 3, kMerge = 4 };
constexpr int kNumStages = 5;
const char* StageName(Stage stage);  // images | graph | chunk | infer | merge
Stage StageFromName(const std::string& name);

struct StageRecord {
  std::string fingerprint;   // of the stage's inputs and options (hex)
  double seconds = 0;        // of the run that produced the output
  size_t peak_rss_bytes = 0; // the process's peak resident memory when the stage finished
  std::string finished_at;   // ISO 8601, UTC
};

// This machine's name (gethostname; "unknown" when it fails): a prediction's and a lock's host.
std::string HostName();

// The sidecar of one chunk's prediction file.
struct PredictionRecord {
  std::string fingerprint;  // the inference fingerprint the prediction belongs to
  double seconds = 0;
  int attempts = 0;
  size_t device = 0;
  std::string backbone;
  std::string host;         // the machine that predicted it
  std::vector<image_t> registered;  // the images the prediction registered
};

class Workspace {
 public:
  // Creates the folder when it does not exist.
  explicit Workspace(std::filesystem::path root);

  const std::filesystem::path& root() const { return root_; }
  std::filesystem::path StageFolder(Stage stage) const;
  std::filesystem::path SettingsPath() const { return root_ / "workspace.json"; }
  std::filesystem::path FeaturesFolder() const { return root_ / "features"; }
  std::filesystem::path PredictionPath(chunk_t chunk_id) const;
  std::filesystem::path PredictionRecordPath(chunk_t chunk_id) const;  // its sidecar, chunk_NNNNN.json
  // Removes a chunk's sidecar: its prediction no longer counts, and the next inference makes it.
  void ForgetPrediction(chunk_t chunk_id) const;
  // The rescue chunks of the current inference (predictions/rescue.json).
  std::filesystem::path RescuePlanPath() const { return StageFolder(Stage::kInfer) / "rescue.json"; }
  std::filesystem::path ReconstructionPath() const { return StageFolder(Stage::kMerge) / "reconstruction.g3r"; }
  std::filesystem::path ExportsFolder() const { return root_ / "exports"; }
  std::filesystem::path EvalFolder() const { return root_ / "eval"; }
  std::filesystem::path ReportFolder() const { return root_ / "report"; }
  std::filesystem::path SummaryPath() const { return root_ / "summary.json"; }

  std::optional<StageRecord> ReadRecord(Stage stage) const;
  void WriteRecord(Stage stage, const StageRecord& record) const;
  // Whether the stage's recorded result belongs to `fingerprint` and `files` exist.
  bool HasResult(Stage stage, const std::string& fingerprint, const std::vector<std::filesystem::path>& files) const;
  // Records the stage's result as produced now: `fingerprint`, `seconds`, the peak memory so far.
  void RecordResult(Stage stage, const std::string& fingerprint, double seconds) const;
  // Forgets the stage's record (its files are overwritten by the next run of the stage); for
  // kInfer, every prediction's sidecar too.
  void ForgetRecord(Stage stage) const;

  std::optional<PredictionRecord> ReadPredictionRecord(chunk_t chunk_id) const;
  void WritePredictionRecord(chunk_t chunk_id, const PredictionRecord& record) const;
  // Chunk ids with a prediction file whose sidecar carries `fingerprint`, ascending.
  std::vector<chunk_t> PredictedChunks(const std::string& fingerprint) const;

  // The rescue chunks planned for the inference `fingerprint` (RescuePlanPath); nullopt when
  // none were, or for another fingerprint, or the file is unreadable (a warning: plan again).
  std::optional<std::vector<Chunk>> ReadRescuePlan(const std::string& fingerprint) const;
  void WriteRescuePlan(const std::string& fingerprint, const std::vector<Chunk>& chunks) const;

 private:
  std::filesystem::path root_;
};

// The advisory lock (flock) of the process that writes a workspace, on WORKSPACE/.g3ar.lock,
// which names the holder (pid, host, start time). Commands that write (run, graph, chunk,
// infer, merge, export, eval) take it before their first write; `g3ar info` and other readers
// take none. A second process refuses with the holder's pid instead of interleaving its files
// with the first one's. The kernel drops the lock when its process ends, kill -9 included, so no
// lock outlives its holder. Pipelines of one process share one lock (a Python session may
// open a workspace twice). A workspace this process may not write (a read-only file system, no
// write permission) is not locked: Acquire returns null, and what the call writes fails on its own. Taking the lock removes the temporary files (core/atomic_file.h) that killed
// processes left in the workspace.
class WorkspaceLock {
 public:
  // Throws std::runtime_error when another process holds the lock.
  static std::shared_ptr<WorkspaceLock> Acquire(const std::filesystem::path& root);
  ~WorkspaceLock();
  WorkspaceLock(const WorkspaceLock&) = delete;
  WorkspaceLock& operator=(const WorkspaceLock&) = delete;

  static std::filesystem::path PathFor(const std::filesystem::path& root) { return root / ".g3ar.lock"; }
  // Temporary files removed when the lock was taken.
  size_t removed_temporaries() const { return removed_temporaries_; }

 private:
  WorkspaceLock(std::string key, int fd) : key_(std::move(key)), fd_(fd) {}
  std::string key_;
  int fd_ = -1;
  size_t removed_temporaries_ = 0;
};

// 64-bit FNV-1a of the parts, as 16 hex digits (stage fingerprints).
std::string Fingerprint(const std::vector<std::string>& parts);
// Now, as ISO 8601 UTC.
std::string NowUtc();

}  // namespace g3ar
