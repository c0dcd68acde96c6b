// The container every g3ar binary file uses: an 8-byte magic naming the content, a format
// version, the payload size and a CRC-32 of the payload, then the payload (little-endian).
// Readers check all four before parsing and every size while parsing, so a truncated or
// corrupted file gives an error that names the file and the field, never garbage.
// Files are written to a temporary name and renamed, so a crash never leaves half a file.
#pragma once

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "g3ar/core/error.h"

namespace g3ar {

// The most images a file g3ar reads may describe: 250 times the largest surveys users bring
// (40,761 photos). A count read from a file is checked against it before anything is sized by
// it (a graph of 2^32 isolated images would ask for 100 GB).
inline constexpr uint64_t kMaxImages = 10'000'000;

uint32_t Crc32(const void* data, size_t size);

class BinaryWriter {
 public:
  template <typename T>
  void Write(const T& value) {
    static_assert(std::is_trivially_copyable_v<T>);
    Append(&value, sizeof(T));
  }
  template <typename T>
  void WriteArray(const T* values, size_t count) {
    static_assert(std::is_trivially_copyable_v<T>);
    Write<uint64_t>(count);
    Append(values, count * sizeof(T));
  }
  template <typename T>
  void WriteVector(const std::vector<T>& values) {
    WriteArray(values.data(), values.size());
  }
  void WriteString(const std::string& text) { WriteArray(text.data(), text.size()); }
  // Bytes as they are, with no count (fixed layouts of other formats: LAS).
  void WriteRaw(const std::string& bytes) { Append(bytes.data(), bytes.size()); }
  const std::string& buffer() const { return buffer_; }

 private:
  void Append(const void* data, size_t size) {
    buffer_.append(static_cast<const char*>(data), size);
  }
  std::string buffer_;
};

class BinaryReader {
 public:
  BinaryReader(const std::string& payload, std::string source)
      : data_(payload.data()), size_(payload.size()), source_(std::move(source)) {}

  template <typename T>
  T Read(const char* field) {
    static_assert(std::is_trivially_copyable_v<T>);
    T value;
    Take(&value, sizeof(T), field);
    return value;
  }
  // Reads an element count and checks that that many elements of `element_size` bytes remain.
  uint64_t ReadCount(const char* field, size_t element_size);
  template <typename T>
  void ReadArrayInto(T* values, size_t expected_count, const char* field) {
    const uint64_t count = ReadCount(field, sizeof(T));
    G3AR_CHECK_ARG(count == expected_count, "{}: field '{}' holds {} elements, expected {}",
                   source_, field, count, expected_count);
    Take(values, count * sizeof(T), field);
  }
  template <typename T>
  std::vector<T> ReadVector(const char* field) {
    const uint64_t count = ReadCount(field, sizeof(T));
    std::vector<T> values(count);
    Take(values.data(), count * sizeof(T), field);
    return values;
  }
  std::string ReadString(const char* field);
  size_t remaining() const { return size_ - offset_; }
  // Throws unless every byte was consumed (trailing bytes mean a format mismatch).
  void ExpectEnd() const;
  const std::string& source() const { return source_; }

 private:
  void Take(void* out, size_t size, const char* field);

  const char* data_;
  size_t size_;
  size_t offset_ = 0;
  std::string source_;
};

// `magic` must be exactly 8 characters.
// Writes `text` through AtomicFileWriter (core/atomic_file.h): a reader never sees half a file,
// a failed write leaves the old one, and a hard link to the old file keeps the old content.
void WriteTextFile(const std::filesystem::path& path, const std::string& text);
// The whole file; throws std::invalid_argument when it cannot be read.
std::string ReadTextFile(const std::filesystem::path& path);

void WriteBinaryFile(const std::filesystem::path& path, const char* magic, uint32_t version,
                     const std::string& payload);
// Returns the payload; `version` receives the file's version, which must be in
// [1, max_version].
std::string ReadBinaryFile(const std::filesystem::path& path, const char* magic,
                           uint32_t max_version, uint32_t* version);


// Files read in pieces (a chunk prediction of hundreds of megabytes, one image's rasters at a
// time): the same header, whose size and CRC-32 cover only the payload's head (an index of
// where the sections after it lie, each with its own CRC-32).
void WriteSectionedBinaryFile(const std::filesystem::path& path, const char* magic, uint32_t version,
                              const std::string& head, const std::string& sections);

class SectionedFileReader {
 public:
  // Opens `path` and checks its magic and version (1..max_version), the head's size against the
  // file and the head's CRC-32. For a plain container file (version 1 predictions) the head is
  // the whole payload and there are no sections.
  SectionedFileReader(const std::filesystem::path& path, const char* magic, uint32_t max_version);
  uint32_t version() const { return version_; }
  const std::string& head() const { return head_; }
  std::string TakeHead() { return std::move(head_); }  // head() is empty afterwards
  // Bytes after the head: the file's size less the header and the head.
  uint64_t section_bytes() const { return section_bytes_; }
  // Bytes [offset, offset + size) after the head, checked against `crc`; `what` names them in errors.
  std::string ReadSection(uint64_t offset, uint64_t size, uint32_t crc, const std::string& what);
  const std::string& source() const { return source_; }

 private:
  std::string source_;
  std::ifstream stream_;
  uint32_t version_ = 0;
  std::string head_;
  uint64_t section_bytes_ = 0;
};
}  // namespace g3ar
