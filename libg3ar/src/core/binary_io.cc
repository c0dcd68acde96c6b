#include "g3ar/core/binary_io.h"

#include "g3ar/core/atomic_file.h"

#include <array>
#include <cstring>
#include <fstream>
#include <sstream>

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

void WriteTextFile(const fs::path& path, const std::string& text) { WriteFileAtomically(path, text); }

std::string ReadTextFile(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  G3AR_CHECK_ARG(in.good(), "cannot read {}", path.string());
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

void WriteBinaryFile(const fs::path& path, const char* magic, uint32_t version,
                     const std::string& payload) {
  WriteSectionedBinaryFile(path, magic, version, payload, std::string());  // the head is the payload
}

std::string ReadBinaryFile(const fs::path& path, const char* magic, uint32_t max_version,
                           uint32_t* version) {
  SectionedFileReader file(path, magic, max_version);  // a plain file is a head with no sections
  G3AR_CHECK_ARG(file.section_bytes() == 0, "{}: truncated or padded file: {} bytes after the payload",
                 path.string(), file.section_bytes());
  *version = file.version();
  return file.TakeHead();
}


void WriteSectionedBinaryFile(const fs::path& path, const char* magic, uint32_t version, const std::string& head,
                              const std::string& sections) {
  G3AR_CHECK_ARG(std::strlen(magic) == kMagicSize, "binary magic must be 8 characters");
  AtomicFileWriter writer(path);
  std::ostream& stream = writer.stream();
  const uint64_t head_size = head.size();
  const uint32_t crc = Crc32(head.data(), head.size());
  stream.write(magic, kMagicSize);
  stream.write(reinterpret_cast<const char*>(&version), sizeof(version));
  stream.write(reinterpret_cast<const char*>(&head_size), sizeof(head_size));
  stream.write(reinterpret_cast<const char*>(&crc), sizeof(crc));
  stream.write(head.data(), static_cast<std::streamsize>(head.size()));
  stream.write(sections.data(), static_cast<std::streamsize>(sections.size()));
  writer.Commit();
}

SectionedFileReader::SectionedFileReader(const fs::path& path, const char* magic, uint32_t max_version)
    : source_(path.string()), stream_(path, std::ios::binary | std::ios::ate) {
  G3AR_CHECK_ARG(stream_.good(), "cannot open {}", source_);
  const uint64_t file_size = static_cast<uint64_t>(stream_.tellg());
  G3AR_CHECK_ARG(file_size >= kHeaderSize, "{}: truncated file ({} bytes, smaller than the {}-byte header)", source_,
                 file_size, kHeaderSize);
  char header[kHeaderSize];
  stream_.seekg(0);
  stream_.read(header, kHeaderSize);
  G3AR_CHECK_ARG(stream_.good(), "reading {} failed", source_);
  G3AR_CHECK_ARG(std::memcmp(header, magic, kMagicSize) == 0, "{}: not a {} file (magic '{}')", source_,
                 std::string(magic, kMagicSize), std::string(header, kMagicSize));
  uint64_t head_size = 0;
  uint32_t crc = 0;
  std::memcpy(&version_, header + kMagicSize, sizeof(uint32_t));
  std::memcpy(&head_size, header + kMagicSize + 4, sizeof(uint64_t));
  std::memcpy(&crc, header + kMagicSize + 12, sizeof(uint32_t));
  G3AR_CHECK_ARG(version_ >= 1 && version_ <= max_version,
                 "{}: format version {} is not supported (this build reads 1..{})", source_, version_, max_version);
  G3AR_CHECK_ARG(head_size <= file_size - kHeaderSize,
                 "{}: truncated file: header announces {} bytes, file holds {} after the header", source_, head_size,
                 file_size - kHeaderSize);
  head_.resize(static_cast<size_t>(head_size));
  stream_.read(head_.data(), static_cast<std::streamsize>(head_size));
  G3AR_CHECK_ARG(stream_.good(), "reading {} failed", source_);
  G3AR_CHECK_ARG(Crc32(head_.data(), head_.size()) == crc, "{}: corrupt file (CRC-32 mismatch)", source_);
  section_bytes_ = file_size - kHeaderSize - head_size;
}

std::string SectionedFileReader::ReadSection(uint64_t offset, uint64_t size, uint32_t crc, const std::string& what) {
  G3AR_CHECK_ARG(offset <= section_bytes_ && size <= section_bytes_ - offset,
                 "{}: truncated file: {} lie at bytes {}..{} after the index, the file holds {}", source_, what,
                 offset, offset + size, section_bytes_);
  std::string bytes(static_cast<size_t>(size), '\0');
  stream_.clear();
  stream_.seekg(static_cast<std::streamoff>(kHeaderSize + head_.size() + offset));
  stream_.read(bytes.data(), static_cast<std::streamsize>(size));
  G3AR_CHECK_ARG(stream_.good(), "reading {} of {} failed", what, source_);
  G3AR_CHECK_ARG(Crc32(bytes.data(), bytes.size()) == crc, "{}: corrupt file (CRC-32 mismatch in {})", source_, what);
  return bytes;
}

}  // namespace g3ar
