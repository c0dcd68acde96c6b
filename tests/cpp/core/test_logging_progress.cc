#include <algorithm>
#include <atomic>
#include <chrono>
#include <map>
#include <mutex>
#include <thread>
#include <vector>

#include <catch2/catch.hpp>

#include "g3ar/core/logging.h"
#include "g3ar/core/progress.h"
#include "g3ar/core/threading.h"

using namespace g3ar;

TEST_CASE("log level filters messages and a sink receives them") {
  std::vector<std::pair<LogLevel, std::string>> received;
  SetLogSink([&](LogLevel level, const std::string& message) { received.emplace_back(level, message); });
  SetLogLevel(LogLevel::kWarning);
  LogInfo("hidden {}", 1);
  LogWarning("shown {} of {}", 2, 3);
  SetLogLevel(LogLevel::kInfo);
  SetLogSink({});
  REQUIRE(received.size() == 1);
  REQUIRE(received[0].first == LogLevel::kWarning);
  REQUIRE(received[0].second == "shown 2 of 3");
  REQUIRE(LogLevelFromName("debug") == LogLevel::kDebug);
  REQUIRE_THROWS_AS(LogLevelFromName("loud"), std::invalid_argument);
}

TEST_CASE("progress reporter counts concurrent advances and renders a bar") {
  std::atomic<size_t> callbacks{0};
  size_t last_done = 0;
  {
    ProgressReporter progress("verify", 1000, ProgressDisplay::kNever,
                              [&](size_t done, size_t total) {
                                ++callbacks;
                                REQUIRE(total == 1000);
                                last_done = std::max(last_done, done);
                              });
    REQUIRE_FALSE(progress.drawing());
    ParallelFor(1000, 2, [&](size_t) { progress.Advance(); });
    REQUIRE(progress.done() == 1000);
    const std::string line = progress.Render();
    REQUIRE(line.rfind("verify [##############################] 1000/1000", 0) == 0);
  }
  REQUIRE(callbacks.load() == 1000);
  REQUIRE(last_done == 1000);
  ProgressReporter half("half", 10, ProgressDisplay::kNever);
  half.Advance(5);
  REQUIRE(half.Render().find("[###############...............] 5/10") != std::string::npos);
}

TEST_CASE("ParallelFor runs every index once and rethrows a task's exception") {
  std::vector<int> hits(500, 0);
  ParallelFor(hits.size(), 2, [&](size_t i) { hits[i] += 1; });
  for (int h : hits) REQUIRE(h == 1);
  REQUIRE_THROWS_WITH(ParallelFor(100, 2,
                                  [](size_t i) {
                                    if (i == 37) throw std::runtime_error("task 37 failed");
                                  }),
                      "task 37 failed");
}

TEST_CASE("the process's thread limit caps every pool ParallelFor starts, whatever it asks for") {
  REQUIRE(ThreadLimit() == 0);
  const int cores = ResolveNumThreads(-1);
  REQUIRE(cores >= 1);
  REQUIRE(ResolveNumThreads(6) == 6);  // no limit: what is asked for
  SetThreadLimit(1);
  REQUIRE(ThreadLimit() == 1);
  REQUIRE(ResolveNumThreads(-1) == 1);
  REQUIRE(ResolveNumThreads(6) == 1);
  // Asking for all cores or for 8 threads: every task runs on the calling thread.
  for (int requested : {-1, 8}) {
    std::vector<std::thread::id> ran_on(64);
    ParallelFor(ran_on.size(), requested, [&](size_t i) {
      ran_on[i] = std::this_thread::get_id();
      std::this_thread::sleep_for(std::chrono::microseconds(200));  // room for another thread to join in
    });
    for (const std::thread::id& id : ran_on) REQUIRE(id == std::this_thread::get_id());
  }
  SetThreadLimit(3);
  REQUIRE(ResolveNumThreads(8) == 3);
  REQUIRE(ResolveNumThreads(2) == 2);
  SetThreadLimit(-5);  // <= 0: none
  REQUIRE(ThreadLimit() == 0);
  REQUIRE(ResolveNumThreads(-1) == cores);
}

TEST_CASE("the progress sink hears every reporter, throttled, first and last included, and survives a failing sink") {
  std::mutex mutex;
  std::vector<ProgressUpdate> heard;
  SetProgressSink([&](const ProgressUpdate& update) {
    std::lock_guard<std::mutex> lock(mutex);
    heard.push_back(update);
  });
  {
    ProgressReporter progress("features", 400, ProgressDisplay::kNever);
    ParallelFor(400, 2, [&](size_t) {
      progress.Advance();
      std::this_thread::sleep_for(std::chrono::microseconds(500));
    });
    progress.Finish();
    progress.Finish();  // idempotent: one finished update
  }
  {
    ProgressReporter second("infer", 3, ProgressDisplay::kNever);
    second.Advance(3);
  }  // the destructor finishes it
  SetProgressSink({});
  { ProgressReporter unheard("merge", 2, ProgressDisplay::kNever); unheard.Advance(2); }
  std::map<uint64_t, std::vector<ProgressUpdate>> by_reporter;
  for (const ProgressUpdate& update : heard) by_reporter[update.reporter].push_back(update);
  REQUIRE(by_reporter.size() == 2);
  for (const auto& entry : by_reporter) {
    const std::vector<ProgressUpdate>& updates = entry.second;
    REQUIRE(updates.front().done == 0);
    REQUIRE_FALSE(updates.front().finished);
    REQUIRE(updates.back().finished);
    REQUIRE(updates.back().done == updates.back().total);
    REQUIRE(std::count_if(updates.begin(), updates.end(), [](const ProgressUpdate& u) { return u.finished; }) == 1);
    for (size_t k = 1; k < updates.size(); ++k) REQUIRE(updates[k].done >= updates[k - 1].done);
  }
  const std::vector<ProgressUpdate>& features = by_reporter.begin()->second;
  REQUIRE(features.front().label == "features");
  REQUIRE(features.back().total == 400);
  // 400 advances over >= 0.1 s: throttled to one update per 100 ms, plus the first and the last.
  REQUIRE(features.size() < 400 / 4);
  REQUIRE(features.size() <= static_cast<size_t>(features.back().seconds / 0.1) + 3);
  REQUIRE(std::next(by_reporter.begin())->second.front().label == "infer");
  // A sink that throws: the work goes on (a warning says the display failed).
  int calls = 0;
  SetProgressSink([&](const ProgressUpdate&) {
    ++calls;
    throw std::runtime_error("display gone");
  });
  {
    ProgressReporter progress("render", 5, ProgressDisplay::kNever);
    std::this_thread::sleep_for(std::chrono::milliseconds(120));
    REQUIRE_NOTHROW(progress.Advance(5));
    REQUIRE(progress.done() == 5);
  }
  REQUIRE(calls == 1);  // the first update failed: none after it, not even the last
  SetProgressSink({});
}
