#include "g3ar/core/atomic_file.h"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <streambuf>
#include <vector>

#include <fmt/format.h>

#include "g3ar/core/error.h"

namespace g3ar {
namespace fs = std::filesystem;

namespace {

constexpr const char* kTemporaryMarker = ".g3ar-tmp-";
constexpr size_t kBufferBytes = size_t{1} << 20;

std::atomic<uint64_t> next_temporary{0};

void SyncFolder(const fs::path& folder) {
  const int fd = ::open(folder.empty() ? "." : folder.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return;  // the rename is done; a folder that cannot be opened only loses durability
  ::fsync(fd);
  ::close(fd);
}

}  // namespace

namespace internal {

std::string WriteErrorMessage(const fs::path& path, int error) {
  if (error == ENOSPC || error == EDQUOT) {
    return fmt::format("disk full: cannot write {} ({}); free space and run again", path.string(),
                       std::strerror(error));
  }
  return fmt::format("cannot write {}: {}", path.string(), std::strerror(error));
}

int WriteAll(int fd, const char* data, size_t size) {
  while (size > 0) {
    const ssize_t written = ::write(fd, data, size);
    if (written < 0) {
      if (errno == EINTR) continue;
      return errno;
    }
    if (written == 0) return EIO;
    data += written;
    size -= static_cast<size_t>(written);
  }
  return 0;
}

}  // namespace internal

// A stream buffer over a file descriptor that keeps the first error (errno) of its writes.
class AtomicFileWriter::Buffer : public std::streambuf {
 public:
  explicit Buffer(int fd) : fd_(fd), bytes_(kBufferBytes) { setp(bytes_.data(), bytes_.data() + bytes_.size()); }
  ~Buffer() override { Close(); }

  int error() const { return error_; }
  int fd() const { return fd_; }
  // Writes what is buffered; false on an error (kept in error()).
  bool Drain() {
    if (error_ == 0 && pptr() > pbase()) error_ = internal::WriteAll(fd_, pbase(), static_cast<size_t>(pptr() - pbase()));
    setp(bytes_.data(), bytes_.data() + bytes_.size());
    return error_ == 0;
  }
  int Close() {
    if (fd_ < 0) return 0;
    const int result = ::close(fd_);
    fd_ = -1;
    return result == 0 ? 0 : errno;
  }

 protected:
  int_type overflow(int_type c) override {
    if (!Drain()) return traits_type::eof();
    if (!traits_type::eq_int_type(c, traits_type::eof())) {
      *pptr() = traits_type::to_char_type(c);
      pbump(1);
    }
    return traits_type::not_eof(c);
  }
  std::streamsize xsputn(const char* data, std::streamsize size) override {
    if (size >= static_cast<std::streamsize>(bytes_.size())) {  // large blocks go straight to the file
      if (!Drain()) return 0;
      error_ = internal::WriteAll(fd_, data, static_cast<size_t>(size));
      return error_ == 0 ? size : 0;
    }
    return std::streambuf::xsputn(data, size);
  }
  int sync() override { return Drain() ? 0 : -1; }

 private:
  int fd_;
  std::vector<char> bytes_;
  int error_ = 0;
};

AtomicFileWriter::AtomicFileWriter(fs::path target) : target_(std::move(target)) {
  G3AR_CHECK_ARG(!target_.filename().empty(), "cannot write '{}': not a file name", target_.string());
  // What the rename would replace: a regular file, or a link (replaced itself, not written
  // through: no link, say one planted in a workspace, leads a write elsewhere). A device, a
  // fifo or a folder, or a link to one, is refused: the rename would replace the device node.
  std::error_code status_error;
  const fs::file_status status = fs::status(target_, status_error);  // of what a link names
  G3AR_CHECK_ARG(!fs::exists(status) || fs::is_regular_file(status),
                 "cannot write {}: it exists and is not a regular file (a device, a fifo or a folder); name a file",
                 target_.string());
  const fs::path folder = target_.parent_path();
  if (!folder.empty()) {
    std::error_code error;
    fs::create_directories(folder, error);
    if (error) G3AR_THROW_RUNTIME("cannot create the folder {}: {}", folder.string(), error.message());
  }
  temporary_ = target_;
  temporary_ += fmt::format("{}{}-{}", kTemporaryMarker, ::getpid(), next_temporary.fetch_add(1));
  const int fd = ::open(temporary_.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) G3AR_THROW_RUNTIME("{}", internal::WriteErrorMessage(temporary_, errno));
  buffer_ = std::make_unique<Buffer>(fd);
  stream_ = std::make_unique<std::ostream>(buffer_.get());
}

AtomicFileWriter::~AtomicFileWriter() {
  if (committed_) return;
  stream_.reset();
  buffer_.reset();  // closes without writing what is left
  std::error_code ignored;
  fs::remove(temporary_, ignored);
}

std::ostream& AtomicFileWriter::stream() { return *stream_; }

void AtomicFileWriter::Commit() {
  G3AR_CHECK_ARG(!committed_, "{} was committed already", target_.string());
  stream_->flush();
  int error = buffer_->Drain() ? 0 : buffer_->error();
  if (error == 0 && !*stream_) error = EIO;  // a formatting failure of the stream itself
  if (error == 0 && ::fsync(buffer_->fd()) != 0) error = errno;
  if (error == 0) error = buffer_->Close();
  if (error != 0) {
    stream_.reset();
    buffer_.reset();
    std::error_code ignored;
    fs::remove(temporary_, ignored);
    committed_ = true;  // nothing left to remove
    G3AR_THROW_RUNTIME("{}", internal::WriteErrorMessage(target_, error));
  }
  if (::rename(temporary_.c_str(), target_.c_str()) != 0) {
    const int rename_error = errno;
    std::error_code ignored;
    fs::remove(temporary_, ignored);
    committed_ = true;
    G3AR_THROW_RUNTIME("cannot rename {} to {}: {}", temporary_.string(), target_.string(),
                       std::strerror(rename_error));
  }
  committed_ = true;
  SyncFolder(target_.parent_path());
}

void WriteFileAtomically(const fs::path& path, std::string_view bytes) {
  AtomicFileWriter writer(path);
  writer.stream().write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  writer.Commit();
}

bool IsAtomicTemporary(const fs::path& path) {
  return path.filename().string().find(kTemporaryMarker) != std::string::npos;
}

long AtomicTemporaryPid(const fs::path& path) {
  const std::string name = path.filename().string();
  const size_t marker = name.rfind(kTemporaryMarker);
  return marker == std::string::npos ? 0 : std::strtol(name.c_str() + marker + std::strlen(kTemporaryMarker), nullptr, 10);
}

}  // namespace g3ar
