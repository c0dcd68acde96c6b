#include "g3ar/io/ply.h"

#include <cstring>
#include <fstream>
#include <sstream>
#include <string>

#include "g3ar/core/atomic_file.h"
#include "g3ar/core/error.h"

namespace g3ar {

void WritePly(const std::filesystem::path& path, const PointCloud& cloud) {
  G3AR_CHECK_ARG(cloud.colors.size() == cloud.points.size(),
                 "PLY: {} points but {} colours", cloud.points.size(), cloud.colors.size());
  G3AR_CHECK_ARG(cloud.confidence.empty() || cloud.confidence.size() == cloud.points.size(),
                 "PLY: {} points but {} confidences", cloud.points.size(), cloud.confidence.size());
  const bool precise = !cloud.precise_points.empty();
  G3AR_CHECK_ARG(!precise || cloud.precise_points.size() == cloud.colors.size(), "PLY: {} precise points but {} colours",
                 cloud.precise_points.size(), cloud.colors.size());
  AtomicFileWriter file(path);
  std::ostream& out = file.stream();
  const bool with_confidence = !cloud.confidence.empty();
  const char* type = precise ? "double" : "float";
  out << "ply\nformat binary_little_endian 1.0\nelement vertex " << cloud.colors.size() << "\nproperty " << type
      << " x\nproperty " << type << " y\nproperty " << type
      << " z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
      << (with_confidence ? "property float confidence\n" : "") << "end_header\n";
  const size_t xyz_size = precise ? 24 : 12;
  std::vector<char> record(xyz_size + 3 + (with_confidence ? 4 : 0));
  for (size_t i = 0; i < cloud.colors.size(); ++i) {
    std::memcpy(record.data(), precise ? static_cast<const void*>(cloud.precise_points[i].data())
                                       : static_cast<const void*>(cloud.points[i].data()),
                xyz_size);
    std::memcpy(record.data() + xyz_size, cloud.colors[i].data(), 3);
    if (with_confidence) std::memcpy(record.data() + xyz_size + 3, &cloud.confidence[i], 4);
    out.write(record.data(), static_cast<std::streamsize>(record.size()));
  }
  file.Commit();
}

PointCloud ReadPly(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  G3AR_CHECK_ARG(in.good(), "cannot open {}", path.string());
  std::string line;
  size_t count = 0;
  bool binary = false, with_confidence = false, header_done = false;
  std::vector<std::string> properties;
  while (std::getline(in, line)) {
    if (line == "end_header") {
      header_done = true;
      break;
    }
    std::istringstream words(line);
    std::string keyword;
    words >> keyword;
    if (keyword == "format") {
      std::string format;
      words >> format;
      binary = format == "binary_little_endian";
    } else if (keyword == "element") {
      std::string element;
      words >> element >> count;
      G3AR_CHECK_ARG(element == "vertex", "{}: only vertex elements are supported", path.string());
    } else if (keyword == "property") {
      std::string type, name;
      words >> type >> name;
      properties.push_back(type + " " + name);
    }
  }
  G3AR_CHECK_ARG(header_done && binary, "{}: not a binary little-endian PLY", path.string());
  const bool precise = !properties.empty() && properties[0] == "double x";
  const std::string type = precise ? "double" : "float";
  const std::vector<std::string> expected = {type + " x", type + " y", type + " z", "uchar red",
                                             "uchar green", "uchar blue"};
  with_confidence = properties.size() == 7 && properties[6] == "float confidence";
  G3AR_CHECK_ARG((properties.size() == 6 || with_confidence) &&
                     std::equal(expected.begin(), expected.end(), properties.begin()),
                 "{}: unsupported vertex properties", path.string());
  // The header's count against the bytes after it, before anything is sized by it.
  const size_t xyz_size = precise ? 24 : 12;
  const size_t record_size = xyz_size + 3 + (with_confidence ? 4 : 0);
  const std::streamoff body = in.tellg();
  in.seekg(0, std::ios::end);
  const std::streamoff end = in.tellg();
  in.seekg(body);
  G3AR_CHECK_ARG(body >= 0 && end >= body && count <= static_cast<uint64_t>(end - body) / record_size,
                 "{}: the header announces {} vertices, the file holds {} bytes of them", path.string(), count,
                 end - body);
  PointCloud cloud;
  cloud.points.resize(count);
  if (precise) cloud.precise_points.resize(count);
  cloud.colors.resize(count);
  if (with_confidence) cloud.confidence.resize(count);
  std::vector<char> record(record_size);
  for (size_t i = 0; i < count; ++i) {
    in.read(record.data(), static_cast<std::streamsize>(record.size()));
    G3AR_CHECK_ARG(in.good(), "{}: truncated at vertex {} of {}", path.string(), i, count);
    if (precise) {
      std::memcpy(cloud.precise_points[i].data(), record.data(), 24);
      cloud.points[i] = cloud.precise_points[i].cast<float>();
    } else {
      std::memcpy(cloud.points[i].data(), record.data(), 12);
    }
    std::memcpy(cloud.colors[i].data(), record.data() + xyz_size, 3);
    if (with_confidence) std::memcpy(&cloud.confidence[i], record.data() + xyz_size + 3, 4);
  }
  return cloud;
}

}  // namespace g3ar
