// Linked into every test executable: the folders FreshTempDir made are removed when the run
// passes, so repeated ctest runs do not fill the disk, and kept when it fails, each one named.
#include <filesystem>
#include <iostream>
#include <set>
#include <system_error>

#define CATCH_CONFIG_EXTERNAL_INTERFACES  // Catch2 v2: the listener base and the run statistics
#include <catch2/catch.hpp>

#include "test_utils.h"

namespace {

class TempDirCleanup : public Catch::TestEventListenerBase {
 public:
  using TestEventListenerBase::TestEventListenerBase;

  void testRunEnded(const Catch::TestRunStats& stats) override {
    const std::set<std::filesystem::path> dirs(g3ar::testing::TempDirsOfThisRun().begin(),
                                               g3ar::testing::TempDirsOfThisRun().end());
    const bool passed = !stats.aborting && stats.totals.assertions.failed == 0 && stats.totals.testCases.failed == 0;
    for (const std::filesystem::path& dir : dirs) {
      if (!passed) {
        std::cerr << "kept for inspection: " << dir.string() << "\n";
        continue;
      }
      std::error_code error;
      std::filesystem::remove_all(dir, error);
      if (error) std::cerr << "could not remove " << dir.string() << ": " << error.message() << "\n";
    }
  }
};

}  // namespace

CATCH_REGISTER_LISTENER(TempDirCleanup)
