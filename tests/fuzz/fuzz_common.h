// What every fuzz target of tests/fuzz shares (docs/reliability.md, "Fuzzing"): a scratch
// folder on a RAM disk for the readers that take paths, the two ways a target feeds bytes to a
// container reader, and the rule that separates a clear error from a finding.
#pragma once

#include <unistd.h>

#include <algorithm>
#include <array>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <typeinfo>

#include "g3ar/core/binary_io.h"
#include "g3ar/core/logging.h"

namespace g3ar::fuzz {

// Only errors are logged: a reader's warnings about damaged input, once per input, would
// otherwise cost more than the reading.
inline const bool kQuiet = (SetLogLevel(LogLevel::kError), true);

// G3AR_FUZZ_TMP, else /dev/shm, else the system's temporary folder: one folder per process
// (libFuzzer's -jobs / -fork run several), removed when the process exits normally.
inline const std::filesystem::path& ScratchFolder() {
  static const std::filesystem::path folder = [] {
    const char* base = std::getenv("G3AR_FUZZ_TMP");
    std::filesystem::path root = base != nullptr               ? std::filesystem::path(base)
                                 : std::filesystem::exists("/dev/shm") ? std::filesystem::path("/dev/shm")
                                                                       : std::filesystem::temp_directory_path();
    std::filesystem::path path = root / ("g3ar_fuzz_" + std::to_string(::getpid()));
    std::filesystem::create_directories(path);
    std::atexit([] { std::error_code ignored; std::filesystem::remove_all(ScratchFolder(), ignored); });
    return path;
  }();
  return folder;
}

// The bytes as the file `name` of the scratch folder (plain stream: the reader is the target).
inline std::filesystem::path WriteScratch(const std::string& name, const void* data, size_t size) {
  const std::filesystem::path path = ScratchFolder() / name;
  if (path.has_parent_path()) std::filesystem::create_directories(path.parent_path());
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(static_cast<const char*>(data), static_cast<std::streamsize>(size));
  out.close();
  if (!out) {
    std::fprintf(stderr, "fuzz: cannot write %s\n", path.c_str());
    std::abort();
  }
  return path;
}

// A container file (core/binary_io.h: magic, version, head size, CRC-32, head, sections) from
// fuzz bytes. Bytes that start with the magic are the file itself, so the header checks are
// fuzzed too; other bytes are byte 0 = the version, then the payload, written with a valid
// header and CRC, so mutations reach the payload's parser instead of stopping at the checksum.
// With `head_length_prefix` (sectioned files) the 4 bytes after the version give the head's
// length and the bytes after the head are the sections.
inline std::filesystem::path WriteContainer(const std::string& name, const char* magic, const uint8_t* data,
                                            size_t size, bool head_length_prefix = false) {
  if (size == 0 || (size >= 8 && std::memcmp(data, magic, 8) == 0)) return WriteScratch(name, data, size);
  const uint32_t version = data[0];
  std::string rest(reinterpret_cast<const char*>(data) + 1, size - 1);
  uint64_t head_size = rest.size();
  if (head_length_prefix) {
    uint32_t prefix = 0;
    if (rest.size() >= 4) {
      std::memcpy(&prefix, rest.data(), 4);
      rest.erase(0, 4);
    }
    head_size = std::min<uint64_t>(prefix, rest.size());
  }
  // The header of core/binary_io.cc's WriteSectionedBinaryFile, built here so that an input costs
  // one plain write (its atomic writer's fsync and rename would cost more than the reading).
  const uint32_t crc = Crc32(rest.data(), static_cast<size_t>(head_size));
  std::string file(magic, 8);
  file.append(reinterpret_cast<const char*>(&version), 4);
  file.append(reinterpret_cast<const char*>(&head_size), 8);
  file.append(reinterpret_cast<const char*>(&crc), 4);
  file += rest;
  return WriteScratch(name, file.data(), file.size());
}

// Inputs that hold several files: each but the last after a 4-byte little-endian length
// (clamped to what is left), the last taking the rest.
struct Part {
  const uint8_t* data;
  size_t size;
};
class Parts {
 public:
  Parts(const uint8_t* data, size_t size) : data_(data), size_(size) {}
  Part Take() {
    uint32_t length = 0;
    if (size_ >= 4) {
      std::memcpy(&length, data_, 4);
      data_ += 4;
      size_ -= 4;
    }
    const Part part{data_, std::min<size_t>(length, size_)};
    data_ += part.size;
    size_ -= part.size;
    return part;
  }
  Part Rest() const { return {data_, size_}; }

 private:
  const uint8_t* data_;
  size_t size_;
};

// A folder of the scratch folder holding one file per name, from the input's parts (Parts).
template <size_t N>
std::filesystem::path WriteFolder(const std::string& folder, const std::array<const char*, N>& names,
                                  const uint8_t* data, size_t size) {
  Parts parts(data, size);
  for (size_t k = 0; k < N; ++k) {
    const Part part = k + 1 < N ? parts.Take() : parts.Rest();
    WriteScratch(folder + "/" + names[k], part.data, part.size);
  }
  return ScratchFolder() / folder;
}

// Runs `read` on fuzz input. g3ar's readers report bad input as std::invalid_argument (the
// file is damaged or not what was asked for) or std::runtime_error (it cannot be read); both
// are the clear errors the readers promise. Any other exception (std::out_of_range from an
// unchecked index, nlohmann::json's type_error, std::bad_alloc from a size taken on trust, ...)
// escaped a reader's checks: the target aborts so that libFuzzer saves the input.
template <typename Read>
void ExpectCleanOutcome(Read&& read) {
  try {
    read();
  } catch (const std::invalid_argument&) {
  } catch (const std::runtime_error&) {
  } catch (const std::exception& error) {
    std::fprintf(stderr, "fuzz: a reader let %s escape: %s\n", typeid(error).name(), error.what());
    std::abort();
  }
}

}  // namespace g3ar::fuzz
