// The atomic writer: a reader sees the old file or the whole new one, a failed or abandoned
// write leaves the old file and no temporary file, and disk-full errors say so with the path.
#include <fcntl.h>
#include <sys/stat.h>
#include <sys/resource.h>
#include <unistd.h>

#include <csignal>
#include <cerrno>
#include <fstream>
#include <sstream>
#include <string>

#include <catch2/catch.hpp>

#include "g3ar/core/atomic_file.h"
#include "g3ar/core/binary_io.h"
#include "test_utils.h"

using namespace g3ar;
using g3ar::testing::FreshTempDir;
namespace fs = std::filesystem;

namespace {

std::string Slurp(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

size_t CountTemporaries(const fs::path& folder) {
  size_t count = 0;
  for (const auto& entry : fs::directory_iterator(folder)) count += IsAtomicTemporary(entry.path());
  return count;
}

}  // namespace

TEST_CASE("an atomic write shows the old file until it commits, then the whole new one") {
  const fs::path folder = FreshTempDir("atomic_commit");
  const fs::path target = folder / "sub" / "stage.json";
  WriteTextFile(target, "old\n");
  {
    AtomicFileWriter writer(target);
    REQUIRE(IsAtomicTemporary(writer.temporary()));
    REQUIRE(writer.temporary().parent_path() == target.parent_path());
    const std::string big(3 << 20, 'x');  // more than the writer's buffer: written straight through
    writer.stream() << "new " << big;
    REQUIRE(Slurp(target) == "old\n");
    REQUIRE(CountTemporaries(target.parent_path()) == 1);
    writer.Commit();
    REQUIRE(Slurp(target) == "new " + big);
  }
  REQUIRE(CountTemporaries(target.parent_path()) == 0);
}

TEST_CASE("an abandoned atomic write leaves the old file and removes its temporary file") {
  const fs::path folder = FreshTempDir("atomic_abandon");
  const fs::path target = folder / "cameras.txt";
  WriteTextFile(target, "old\n");
  {
    AtomicFileWriter writer(target);
    writer.stream() << "half a file";
  }  // no Commit: an exception left the export
  REQUIRE(Slurp(target) == "old\n");
  REQUIRE(CountTemporaries(folder) == 0);
}

TEST_CASE("two writers of one file use different temporary files and the last commit wins whole") {
  const fs::path folder = FreshTempDir("atomic_two");
  const fs::path target = folder / "summary.json";
  AtomicFileWriter first(target), second(target);
  REQUIRE(first.temporary() != second.temporary());
  first.stream() << std::string(1000, 'a');
  second.stream() << std::string(2000, 'b');
  first.Commit();
  second.Commit();
  REQUIRE(Slurp(target) == std::string(2000, 'b'));
  REQUIRE(CountTemporaries(folder) == 0);
}

TEST_CASE("a write the file system refuses throws with the path, keeps the old file and leaves no temporary") {
  const fs::path folder = FreshTempDir("atomic_refused");
  const fs::path target = folder / "chunk_00001.g3p";
  WriteTextFile(target, "old\n");
  // A file size limit makes write(2) fail with EFBIG part way, as a full disk fails with ENOSPC.
  std::signal(SIGXFSZ, SIG_IGN);
  rlimit saved{};
  REQUIRE(getrlimit(RLIMIT_FSIZE, &saved) == 0);
  rlimit limited = saved;
  limited.rlim_cur = 4096;
  REQUIRE(setrlimit(RLIMIT_FSIZE, &limited) == 0);
  std::string message;
  try {
    WriteTextFile(target, std::string(3 << 20, 'x'));
  } catch (const std::runtime_error& error) {
    message = error.what();
  }
  REQUIRE(setrlimit(RLIMIT_FSIZE, &saved) == 0);
  INFO(message);
  REQUIRE(message.find("cannot write " + target.string()) != std::string::npos);
  REQUIRE(Slurp(target) == "old\n");
  REQUIRE(CountTemporaries(folder) == 0);
}

TEST_CASE("a full disk is reported as disk full, with the path") {
  const int fd = ::open("/dev/full", O_WRONLY | O_CLOEXEC);
  if (fd < 0) {
    WARN("/dev/full is not available: the ENOSPC mapping is not checked");
    return;
  }
  const std::string bytes(10000, 'x');
  const int error = internal::WriteAll(fd, bytes.data(), bytes.size());
  ::close(fd);
  REQUIRE(error == ENOSPC);
  const std::string message = internal::WriteErrorMessage("/ws/predictions/stage.json", error);
  REQUIRE(message.rfind("disk full: cannot write /ws/predictions/stage.json", 0) == 0);
  REQUIRE(internal::WriteErrorMessage("/ws/x", EDQUOT).rfind("disk full", 0) == 0);
  REQUIRE(internal::WriteErrorMessage("/ws/x", EIO).rfind("cannot write /ws/x: ", 0) == 0);
}

// Found writing to /dev/full through the Python binding: the rename replaced the device node with
// a regular file. A link is replaced, not written through; a device, a fifo or a folder (or a
// link to one) is refused.
TEST_CASE("an atomic write replaces a symbolic link and refuses a device, a fifo or a folder") {
  const fs::path dir = FreshTempDir("atomic_special");
  WriteFileAtomically(dir / "outside.txt", "old");
  fs::create_symlink(dir / "outside.txt", dir / "link.txt");  // as if planted in a workspace
  WriteFileAtomically(dir / "link.txt", "new");
  REQUIRE_FALSE(fs::is_symlink(dir / "link.txt"));
  REQUIRE(ReadTextFile(dir / "link.txt") == "new");
  REQUIRE(ReadTextFile(dir / "outside.txt") == "old");  // what the link named is untouched
  fs::create_symlink(dir / "not_yet.txt", dir / "dangling.txt");
  WriteFileAtomically(dir / "dangling.txt", "made");
  REQUIRE(ReadTextFile(dir / "dangling.txt") == "made");
  REQUIRE_FALSE(fs::exists(dir / "not_yet.txt"));
  REQUIRE(::mkfifo((dir / "fifo").c_str(), 0644) == 0);
  fs::create_symlink("/dev/null", dir / "stdout");  // as /dev/stdout is a link
  for (const fs::path& special : {fs::path("/dev/null"), dir / "fifo", dir, dir / "stdout"}) {
    const bool was_device = fs::is_character_file(special);
    REQUIRE_THROWS_AS(WriteFileAtomically(special, "x"), std::invalid_argument);
    REQUIRE_THROWS_WITH(WriteFileAtomically(special, "x"), Catch::Contains("is not a regular file"));
    REQUIRE(fs::is_character_file(special) == was_device);  // /dev/null is still the device
  }
  REQUIRE(fs::is_fifo(dir / "fifo"));
  for (const fs::directory_entry& entry : fs::directory_iterator(dir)) REQUIRE_FALSE(IsAtomicTemporary(entry.path()));
}

TEST_CASE("only the atomic writer's own temporary names count as temporary files") {
  REQUIRE(IsAtomicTemporary("ws/features/a.jpg.g3f.g3ar-tmp-1234-7"));
  REQUIRE_FALSE(IsAtomicTemporary("ws/features/a.jpg.g3f"));
  REQUIRE_FALSE(IsAtomicTemporary("ws/features/a.jpg.g3f.tmp"));
  REQUIRE_FALSE(IsAtomicTemporary("ws/g3ar-tmp/stage.json"));
}
