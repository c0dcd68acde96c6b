#include "g3ar/io/las.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <ctime>
#include <fstream>
#include <limits>

#include "g3ar/core/atomic_file.h"
#include "g3ar/core/binary_io.h"
#include "g3ar/core/error.h"
#include "g3ar/core/version.h"

namespace g3ar {
namespace {

constexpr uint16_t kHeaderSize = 375;     // LAS 1.4
constexpr uint16_t kVlrHeaderSize = 54;
constexpr uint16_t kRecordSize7 = 36;     // point data record format 7: format 6 + RGB
constexpr uint16_t kRecordSize6 = 30;
constexpr uint16_t kWktEncodingBit = 1 << 4;
constexpr uint16_t kWktRecordId = 2112;

// A text field of a fixed width: zero-padded, truncated to `width`.
void WriteFixedText(BinaryWriter* out, const std::string& text, size_t width) {
  std::string field = text.substr(0, width);
  field.resize(width, '\0');
  out->WriteRaw(field);
}

template <typename T>
T Get(const std::string& bytes, size_t offset) {
  T value;
  std::memcpy(&value, bytes.data() + offset, sizeof(T));
  return value;
}

}  // namespace

void WriteLas(const std::filesystem::path& path, const LasCloud& cloud, double scale) {
  G3AR_CHECK_ARG(cloud.colors.size() == cloud.points.size(), "LAS: {} points but {} colours", cloud.points.size(),
                 cloud.colors.size());
  G3AR_CHECK_ARG(std::isfinite(scale) && scale > 0, "LAS scale must be positive, got {}", scale);
  G3AR_CHECK_ARG(cloud.wkt.size() + 1 <= std::numeric_limits<uint16_t>::max(), "LAS: a WKT of {} bytes is too long",
                 cloud.wkt.size());
  Eigen::Vector3d min = Eigen::Vector3d::Zero(), max = Eigen::Vector3d::Zero();
  for (size_t k = 0; k < cloud.points.size(); ++k) {
    const Eigen::Vector3d& p = cloud.points[k];
    G3AR_CHECK_ARG(p.allFinite(), "LAS: point {} is not finite", k);
    min = k == 0 ? p : min.cwiseMin(p);
    max = k == 0 ? p : max.cwiseMax(p);
  }
  const Eigen::Vector3d offset = min.array().floor();
  const double limit = static_cast<double>(std::numeric_limits<int32_t>::max());
  for (int axis = 0; axis < 3; ++axis) {
    G3AR_CHECK_ARG((max[axis] - offset[axis]) / scale < limit, "LAS: the cloud spans {} m on axis {}, too wide for "
                   "int32 steps of {} m", max[axis] - min[axis], axis, scale);
  }
  // The points as stored (whole steps of `scale` from the offset), and the header's bounds from
  // those: the spec asks for the extents of the stored coordinates, which rounding can move by
  // half a step from the input's.
  const auto count = [&](size_t k, int axis) {
    return static_cast<int32_t>(std::llround((cloud.points[k][axis] - offset[axis]) / scale));
  };
  for (size_t k = 0; k < cloud.points.size(); ++k) {
    for (int axis = 0; axis < 3; ++axis) {
      const double stored = offset[axis] + count(k, axis) * scale;
      min[axis] = k == 0 ? stored : std::min(min[axis], stored);
      max[axis] = k == 0 ? stored : std::max(max[axis], stored);
    }
  }
  const bool with_wkt = !cloud.wkt.empty();
  const uint32_t vlr_bytes = with_wkt ? kVlrHeaderSize + static_cast<uint32_t>(cloud.wkt.size() + 1) : 0;

  BinaryWriter header;  // little-endian, as LAS is throughout
  WriteFixedText(&header, "LASF", 4);
  header.Write<uint16_t>(0);  // file source id
  header.Write<uint16_t>(with_wkt ? kWktEncodingBit : 0);  // global encoding: the CRS is WKT
  WriteFixedText(&header, "", 16);  // project GUID
  header.Write<uint8_t>(1);
  header.Write<uint8_t>(4);
  WriteFixedText(&header, "g3ar", 32);  // system identifier
  WriteFixedText(&header, std::string("g3ar ") + kVersion, 32);  // generating software
  const std::time_t now = std::time(nullptr);
  std::tm utc{};
  gmtime_r(&now, &utc);
  header.Write<uint16_t>(static_cast<uint16_t>(utc.tm_yday + 1));
  header.Write<uint16_t>(static_cast<uint16_t>(utc.tm_year + 1900));
  header.Write<uint16_t>(kHeaderSize);
  header.Write<uint32_t>(kHeaderSize + vlr_bytes);  // offset to the points
  header.Write<uint32_t>(with_wkt ? 1 : 0);  // variable length records
  header.Write<uint8_t>(7);
  header.Write<uint16_t>(kRecordSize7);
  header.Write<uint32_t>(0);  // legacy counts: 0 for formats 6-10
  for (int r = 0; r < 5; ++r) header.Write<uint32_t>(0);
  for (int axis = 0; axis < 3; ++axis) header.Write<double>(scale);
  for (int axis = 0; axis < 3; ++axis) header.Write<double>(offset[axis]);
  for (int axis = 0; axis < 3; ++axis) {
    header.Write<double>(max[axis]);
    header.Write<double>(min[axis]);
  }
  header.Write<uint64_t>(0);  // waveform data
  header.Write<uint64_t>(0);  // first extended VLR
  header.Write<uint32_t>(0);  // extended VLRs
  header.Write<uint64_t>(cloud.points.size());
  header.Write<uint64_t>(cloud.points.size());  // every point is return 1
  for (int r = 1; r < 15; ++r) header.Write<uint64_t>(0);
  if (header.buffer().size() != kHeaderSize) G3AR_THROW_RUNTIME("LAS header is {} bytes", header.buffer().size());
  if (with_wkt) {
    header.Write<uint16_t>(0);
    WriteFixedText(&header, "LASF_Projection", 16);
    header.Write<uint16_t>(kWktRecordId);
    header.Write<uint16_t>(static_cast<uint16_t>(cloud.wkt.size() + 1));
    WriteFixedText(&header, "OGC WKT coordinate system", 32);
    header.WriteRaw(cloud.wkt);
    header.Write<uint8_t>(0);
  }

  AtomicFileWriter file(path);
  std::ostream& out = file.stream();
  out.write(header.buffer().data(), static_cast<std::streamsize>(header.buffer().size()));
  char record[kRecordSize7];
  for (size_t k = 0; k < cloud.points.size(); ++k) {
    std::memset(record, 0, sizeof(record));
    for (int axis = 0; axis < 3; ++axis) {
      const int32_t stored = count(k, axis);
      std::memcpy(record + 4 * axis, &stored, 4);
    }
    record[14] = 0x11;  // return 1 of 1
    record[16] = 1;     // classification: unclassified
    for (int c = 0; c < 3; ++c) {
      const uint16_t value = static_cast<uint16_t>(cloud.colors[k][c] * 257);  // 8 -> 16 bits
      std::memcpy(record + 30 + 2 * c, &value, 2);
    }
    out.write(record, sizeof(record));
  }
  file.Commit();
}

LasCloud ReadLas(const std::filesystem::path& path, LasHeader* header_out) {
  std::ifstream in(path, std::ios::binary);
  G3AR_CHECK_ARG(in.good(), "cannot open {}", path.string());
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  G3AR_CHECK_ARG(bytes.size() >= kHeaderSize && bytes.compare(0, 4, "LASF") == 0, "{}: not a LAS file",
                 path.string());
  LasHeader header;
  header.global_encoding = Get<uint16_t>(bytes, 6);
  header.version_major = Get<uint8_t>(bytes, 24);
  header.version_minor = Get<uint8_t>(bytes, 25);
  header.generating_software = bytes.substr(58, 32);
  header.generating_software.erase(header.generating_software.find_last_not_of('\0') + 1);
  G3AR_CHECK_ARG(header.version_major == 1 && header.version_minor == 4, "{}: LAS {}.{}, only 1.4 is read",
                 path.string(), header.version_major, header.version_minor);
  const uint16_t header_size = Get<uint16_t>(bytes, 94);
  const uint32_t point_offset = Get<uint32_t>(bytes, 96);
  const uint32_t num_vlrs = Get<uint32_t>(bytes, 100);
  header.point_format = Get<uint8_t>(bytes, 104);
  const uint16_t record_size = Get<uint16_t>(bytes, 105);
  for (int axis = 0; axis < 3; ++axis) {
    header.scale[axis] = Get<double>(bytes, 131 + 8 * axis);
    header.offset[axis] = Get<double>(bytes, 155 + 8 * axis);
    header.max[axis] = Get<double>(bytes, 179 + 16 * axis);
    header.min[axis] = Get<double>(bytes, 187 + 16 * axis);
  }
  header.num_points = Get<uint64_t>(bytes, 247);
  G3AR_CHECK_ARG(header_size >= kHeaderSize && point_offset >= header_size && point_offset <= bytes.size(),
                 "{}: header size {} / point offset {} do not fit the file", path.string(), header_size, point_offset);
  G3AR_CHECK_ARG((header.point_format == 6 && record_size >= kRecordSize6) ||
                     (header.point_format == 7 && record_size >= kRecordSize7),
                 "{}: point format {} with {}-byte records is not read (6 or 7)", path.string(), header.point_format,
                 record_size);
  G3AR_CHECK_ARG(header.num_points <= (bytes.size() - point_offset) / record_size,
                 "{}: the header announces {} points, the file holds {} bytes of them", path.string(),
                 header.num_points, bytes.size() - point_offset);
  LasCloud cloud;
  size_t at = header_size;
  for (uint32_t v = 0; v < num_vlrs; ++v) {
    G3AR_CHECK_ARG(at + kVlrHeaderSize <= point_offset, "{}: record {} runs into the points", path.string(), v);
    const std::string user = bytes.substr(at + 2, 16);
    const uint16_t id = Get<uint16_t>(bytes, at + 18);
    const uint16_t length = Get<uint16_t>(bytes, at + 20);
    G3AR_CHECK_ARG(at + kVlrHeaderSize + length <= point_offset, "{}: record {} runs into the points", path.string(),
                   v);
    if (user.rfind("LASF_Projection", 0) == 0 && id == kWktRecordId) {
      cloud.wkt = bytes.substr(at + kVlrHeaderSize, length);
      cloud.wkt.erase(cloud.wkt.find_last_not_of('\0') + 1);
    }
    at += kVlrHeaderSize + length;
  }
  cloud.points.reserve(header.num_points);
  cloud.colors.reserve(header.num_points);
  for (uint64_t k = 0; k < header.num_points; ++k) {
    const size_t record = point_offset + k * record_size;
    Eigen::Vector3d p;
    for (int axis = 0; axis < 3; ++axis) {
      p[axis] = Get<int32_t>(bytes, record + 4 * axis) * header.scale[axis] + header.offset[axis];
    }
    cloud.points.push_back(p);
    Eigen::Matrix<uint8_t, 3, 1> color = Eigen::Matrix<uint8_t, 3, 1>::Zero();
    if (header.point_format == 7) {
      for (int c = 0; c < 3; ++c) color[c] = static_cast<uint8_t>(Get<uint16_t>(bytes, record + 30 + 2 * c) >> 8);
    }
    cloud.colors.push_back(color);
  }
  if (header_out != nullptr) *header_out = header;
  return cloud;
}

}  // namespace g3ar
