// The binary container's CRC-32: the standard check value, and the 8-byte steps agree with the
// byte-at-a-time definition at every length and alignment.
#include <random>
#include <string>

#include <catch2/catch.hpp>

#include "g3ar/core/binary_io.h"

using namespace g3ar;

namespace {

uint32_t BytewiseCrc32(const unsigned char* bytes, size_t size) {
  uint32_t crc = 0xFFFFFFFFu;
  for (size_t i = 0; i < size; ++i) {
    crc ^= bytes[i];
    for (int k = 0; k < 8; ++k) crc = (crc & 1) ? 0xEDB88320u ^ (crc >> 1) : crc >> 1;
  }
  return crc ^ 0xFFFFFFFFu;
}

}  // namespace

TEST_CASE("CRC-32 gives the standard check value and matches the bytewise definition") {
  const std::string check = "123456789";
  REQUIRE(Crc32(check.data(), check.size()) == 0xCBF43926u);
  REQUIRE(Crc32(nullptr, 0) == 0u);
  std::mt19937 rng(7);
  std::string data(300, '\0');
  for (char& c : data) c = static_cast<char>(rng());
  const auto* bytes = reinterpret_cast<const unsigned char*>(data.data());
  for (size_t offset = 0; offset < 8; ++offset) {
    for (size_t size = 0; size + offset <= data.size(); size += 13) {
      REQUIRE(Crc32(bytes + offset, size) == BytewiseCrc32(bytes + offset, size));
    }
  }
}
