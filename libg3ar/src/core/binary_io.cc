#include "g3ar/core/binary_io.h"

#include <array>
#include <cstring>
#include <fstream>

namespace g3ar {
namespace fs = std::filesystem;

namespace {

constexpr size_t kMagicSize = 8;
constexpr bool kLittleEndian = __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__;
constexpr size_t kHeaderSize = kMagicSize + sizeof(uint32_t) + sizeof(uint64_t) + sizeof(uint32_t);

// Slicing-by-8 tables of the reflected CRC-32 (polynomial 0xEDB88320): table[0] is the byte
// table, table[k][n] the CRC of byte n followed by k zero bytes. Eight bytes per step run about
// five times faster than one (predictions are hundreds of megabytes).
using CrcTables = std::array<std::array<uint32_t, 256>, 8>;

CrcTables MakeCrcTables() {
  CrcTables tables{};
  for (uint32_t n = 0; n < 256; ++n) {
    uint32_t c = n;
    for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
    tables[0][n] = c;
  }
  for (size_t k = 1; k < 8; ++k) {
    for (uint32_t n = 0; n < 256; ++n) tables[k][n] = (tables[k - 1][n] >> 8) ^ tables[0][tables[k - 1][n] & 0xFFu];
  }
  return tables;
}

}  // namespace

uint32_t Crc32(const void* data, size_t size) {
  static const CrcTables t = MakeCrcTables();
  uint32_t crc = 0xFFFFFFFFu;
  const auto* bytes = static_cast<const unsigned char*>(data);
  size_t i = 0;
  for (; i + 8 <= size; i += 8) {
    uint32_t low = 0, high = 0;
    std::memcpy(&low, bytes + i, 4);
    std::memcpy(&high, bytes + i + 4, 4);
    if constexpr (!kLittleEndian) {
      low = __builtin_bswap32(low);
      high = __builtin_bswap32(high);
    }
    low ^= crc;
    crc = t[7][low & 0xFFu] ^ t[6][(low >> 8) & 0xFFu] ^ t[5][(low >> 16) & 0xFFu] ^ t[4][low >> 24] ^
          t[3][high & 0xFFu] ^ t[2][(high >> 8) & 0xFFu] ^ t[1][(high >> 16) & 0xFFu] ^ t[0][high >> 24];
  }
  for (; i < size; ++i) crc = t[0][(crc ^ bytes[i]) & 0xFFu] ^ (crc >> 8);
  return crc ^ 0xFFFFFFFFu;
}

uint64_t BinaryReader::ReadCount(const char* field, size_t element_size) {
  const uint64_t count = Read<uint64_t>(field);
  G3AR_CHECK_ARG(element_size == 0 || count <= remaining() / element_size,
                 "{}: field '{}' claims {} elements of {} bytes but only {} bytes remain "
                 "(truncated or corrupt file)",
                 source_, field, count, element_size, remaining());
  return count;
}

std::string BinaryReader::ReadString(const char* field) {
  const uint64_t count = ReadCount(field, 1);
  std::string text(count, '\0');
  Take(text.data(), count, field);
  return text;
}

void BinaryReader::ExpectEnd() const {
  G3AR_CHECK_ARG(offset_ == size_, "{}: {} unexpected bytes after the last field", source_,
                 size_ - offset_);
}

void BinaryReader::Take(void* out, size_t size, const char* field) {
  G3AR_CHECK_ARG(size <= remaining(),
                 "{}: truncated while reading '{}' (need {} bytes at offset {}, {} remain)",
                 source_, field, size, offset_, remaining());
  if (size > 0) std::memcpy(out, data_ + offset_, size);
  offset_ += size;
}

void WriteTextFile(const fs::path& path, const std::string& text) {
  if (path.has_parent_path()) fs::create_directories(path.parent_path());
  const fs::path temporary = path.string() + ".tmp";
  {
    std::ofstream stream(temporary, std::ios::binary | std::ios::trunc);
    if (!stream) G3AR_THROW_RUNTIME("cannot open {} for writing", temporary.string());
    stream << text;
    if (!stream) G3AR_THROW_RUNTIME("writing {} failed (disk full?)", temporary.string());
  }
  fs::rename(temporary, path);
}

void WriteBinaryFile(const fs::path& path, const char* magic, uint32_t version,
                     const std::string& payload) {
  G3AR_CHECK_ARG(std::strlen(magic) == kMagicSize, "binary magic must be 8 characters");
  if (path.has_parent_path()) fs::create_directories(path.parent_path());
  const fs::path temporary = path.string() + ".tmp";
  {
    std::ofstream stream(temporary, std::ios::binary | std::ios::trunc);
    if (!stream) G3AR_THROW_RUNTIME("cannot open {} for writing", temporary.string());
    const uint64_t payload_size = payload.size();
    const uint32_t crc = Crc32(payload.data(), payload.size());
    stream.write(magic, kMagicSize);
    stream.write(reinterpret_cast<const char*>(&version), sizeof(version));
    stream.write(reinterpret_cast<const char*>(&payload_size), sizeof(payload_size));
    stream.write(reinterpret_cast<const char*>(&crc), sizeof(crc));
    stream.write(payload.data(), static_cast<std::streamsize>(payload.size()));
    if (!stream) G3AR_THROW_RUNTIME("writing {} failed (disk full?)", temporary.string());
  }
  fs::rename(temporary, path);
}

std::string ReadBinaryFile(const fs::path& path, const char* magic, uint32_t max_version,
                           uint32_t* version) {
  std::ifstream stream(path, std::ios::binary | std::ios::ate);
  G3AR_CHECK_ARG(stream.good(), "cannot open {}", path.string());
  std::string bytes(static_cast<size_t>(stream.tellg()), '\0');
  stream.seekg(0);
  stream.read(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  G3AR_CHECK_ARG(stream.good() || stream.eof(), "reading {} failed", path.string());
  G3AR_CHECK_ARG(bytes.size() >= kHeaderSize,
                 "{}: truncated file ({} bytes, smaller than the {}-byte header)", path.string(),
                 bytes.size(), kHeaderSize);
  G3AR_CHECK_ARG(bytes.compare(0, kMagicSize, magic, kMagicSize) == 0,
                 "{}: not a {} file (magic '{}')", path.string(), std::string(magic, kMagicSize),
                 bytes.substr(0, kMagicSize));
  uint64_t payload_size = 0;
  uint32_t crc = 0;
  std::memcpy(version, bytes.data() + kMagicSize, sizeof(uint32_t));
  std::memcpy(&payload_size, bytes.data() + kMagicSize + 4, sizeof(uint64_t));
  std::memcpy(&crc, bytes.data() + kMagicSize + 12, sizeof(uint32_t));
  G3AR_CHECK_ARG(*version >= 1 && *version <= max_version,
                 "{}: format version {} is not supported (this build reads 1..{})",
                 path.string(), *version, max_version);
  G3AR_CHECK_ARG(bytes.size() - kHeaderSize == payload_size,
                 "{}: truncated or padded file: header announces {} payload bytes, file holds {}",
                 path.string(), payload_size, bytes.size() - kHeaderSize);
  bytes.erase(0, kHeaderSize);  // the payload, without another copy
  G3AR_CHECK_ARG(Crc32(bytes.data(), bytes.size()) == crc, "{}: corrupt file (CRC-32 mismatch)", path.string());
  return bytes;
}

}  // namespace g3ar
