// The one way g3ar writes a file: into a temporary file of its own beside the target (a name no
// other process or thread uses), flushed and fsync'ed, then renamed over the target, and the
// folder fsync'ed. A reader sees the old file or the whole new one, never part of one; a write
// that fails (disk full, quota, I/O error) or is abandoned (an exception, a cancelled export)
// removes its temporary file and leaves the target as it was. ENOSPC and EDQUOT are reported as
// "disk full" with the path.
//
//   AtomicFileWriter writer(folder / "cameras.txt");
//   writer.stream() << "# Camera list\n";
//   writer.Commit();  // throws std::runtime_error when any byte could not be written
#pragma once

#include <filesystem>
#include <memory>
#include <ostream>
#include <string>
#include <string_view>

namespace g3ar {

class AtomicFileWriter {
 public:
  // Creates the target's folder when needed and the temporary file; throws std::runtime_error
  // when it cannot. A symbolic link is replaced by the new file, not written through (no link,
  // say one planted in a workspace, leads a write elsewhere); a target that exists and is not a
  // regular file, or a link to one (a device such as /dev/full or /dev/stdout, a fifo, a
  // folder), is refused with std::invalid_argument, as the rename would replace the device node.
  explicit AtomicFileWriter(std::filesystem::path target);
  // Without Commit (an exception, an early return): removes the temporary file.
  ~AtomicFileWriter();
  AtomicFileWriter(const AtomicFileWriter&) = delete;
  AtomicFileWriter& operator=(const AtomicFileWriter&) = delete;

  std::ostream& stream();
  // Flushes, fsyncs and renames the file into place. Throws std::runtime_error (the temporary
  // file removed, the target untouched) when a write failed.
  void Commit();

  const std::filesystem::path& target() const { return target_; }
  const std::filesystem::path& temporary() const { return temporary_; }

 private:
  class Buffer;
  std::filesystem::path target_;
  std::filesystem::path temporary_;
  std::unique_ptr<Buffer> buffer_;
  std::unique_ptr<std::ostream> stream_;
  bool committed_ = false;
};

// AtomicFileWriter for a file whose bytes are at hand.
void WriteFileAtomically(const std::filesystem::path& path, std::string_view bytes);

// Whether a name is a temporary file AtomicFileWriter makes ("NAME.g3ar-tmp-PID-N"), which a
// process killed between creating and renaming it leaves behind.
bool IsAtomicTemporary(const std::filesystem::path& path);
// The pid in such a name (the process that was writing it); 0 for any other name.
long AtomicTemporaryPid(const std::filesystem::path& path);

namespace internal {
// The message of a failed write of `path` with errno `error`: "disk full" for ENOSPC / EDQUOT.
std::string WriteErrorMessage(const std::filesystem::path& path, int error);
// Writes every byte to `fd` (retrying short writes and EINTR); returns 0 or the errno.
int WriteAll(int fd, const char* data, size_t size);
}  // namespace internal

}  // namespace g3ar
