#include <atomic>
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
