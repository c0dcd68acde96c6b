#include "g3ar/io/colmap_text.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <unordered_map>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <fmt/os.h>

#include "g3ar/core/atomic_file.h"
#include "g3ar/core/error.h"

namespace g3ar {
namespace {

const char* ColmapModelName(int model) {
  static const char* const kNames[] = {"SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV"};
  return kNames[model];
}

}  // namespace

int ColmapCameraModel(const Camera& camera) {
  if (!camera.HasDistortion()) return 1;                          // PINHOLE
  if (std::abs(camera.fy - camera.fx) > 1e-9 * camera.fx) return 4;  // OPENCV
  return camera.k2 == 0.0 ? 2 : 3;                                // SIMPLE_RADIAL, RADIAL
}

std::vector<double> ColmapCameraParams(const Camera& camera) {
  const Camera c = camera.WithConvention(PixelConvention::kHalfCenters);
  switch (ColmapCameraModel(c)) {
    case 1:
      return {c.fx, c.fy, c.cx, c.cy};
    case 2:
      return {c.fx, c.cx, c.cy, c.k1};
    case 3:
      return {c.fx, c.cx, c.cy, c.k1, c.k2};
    default:
      return {c.fx, c.fy, c.cx, c.cy, c.k1, c.k2, 0.0, 0.0};
  }
}

void CheckColmapTracks(const std::vector<ColmapImage>& images, const std::vector<ColmapPoint3D>& points) {
  std::unordered_map<image_t, const ColmapImage*> by_id;
  for (const ColmapImage& image : images) {
    G3AR_CHECK_ARG(image.points2D.size() == image.point3D_ids.size(), "COLMAP image {}: {} 2-D points, {} point ids",
                   image.image_id, image.points2D.size(), image.point3D_ids.size());
    by_id.emplace(image.image_id, &image);
  }
  for (const ColmapPoint3D& point : points) {
    for (const auto& [image_id, index] : point.track) {
      const auto it = by_id.find(image_id);
      G3AR_CHECK_ARG(it != by_id.end() && index < it->second->points2D.size() &&
                         it->second->point3D_ids[index] == static_cast<int64_t>(point.point3D_id),
                     "COLMAP point {}: its track names 2-D point {} of image {}, which does not name it back",
                     point.point3D_id, index, image_id);
    }
  }
}

void WriteColmapTextModel(const std::filesystem::path& folder, const std::vector<Camera>& cameras,
                          const std::vector<ColmapImage>& images, const std::vector<ColmapPoint3D>& points) {
  CheckColmapTracks(images, points);
  for (const ColmapImage& image : images) {  // before any file is written
    G3AR_CHECK_ARG(image.name.find_first_of(" \n") == std::string::npos,
                   "COLMAP image names cannot hold spaces or newlines: '{}'", image.name);
  }
  // All three written before any is renamed into place: a failure leaves the old model whole.
  AtomicFileWriter cameras_file(folder / "cameras.txt"), images_file(folder / "images.txt"),
      points_file(folder / "points3D.txt");
  {
    std::ostream& out = cameras_file.stream();
    out << "# Camera list with one line of data per camera:\n"
           "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
        << "# Number of cameras: " << cameras.size() << "\n";
    for (const Camera& camera : cameras) {
      camera.Check();
      out << fmt::format("{} {} {} {} {:.17g}\n", camera.camera_id + 1, ColmapModelName(ColmapCameraModel(camera)),
                         camera.width, camera.height, fmt::join(ColmapCameraParams(camera), " "));
    }
  }
  size_t observations = 0;
  for (const ColmapPoint3D& point : points) observations += point.track.size();
  {
    std::ostream& out = images_file.stream();
    out << "# Image list with two lines of data per image:\n"
           "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
           "#   POINTS2D[] as (X, Y, POINT3D_ID)\n"
        << fmt::format("# Number of images: {}, mean observations per image: {}\n", images.size(),
                       images.empty() ? 0.0 : static_cast<double>(observations) / images.size());
    for (const ColmapImage& image : images) {
      const Eigen::Vector4d q = QuaternionToWxyz(image.cam_from_world.rotation);
      const Eigen::Vector3d& t = image.cam_from_world.translation;
      out << fmt::format("{} {:.17g} {:.17g} {:.17g} {:.17g} {:.17g} {:.17g} {:.17g} {} {}\n",
                         image.image_id + 1, q[0], q[1], q[2], q[3], t[0], t[1], t[2],
                         image.camera_id + 1, image.name);
      std::string line;
      for (size_t k = 0; k < image.points2D.size(); ++k) {
        const Eigen::Vector2d& xy = image.points2D[k];
        const int64_t id = image.point3D_ids[k];
        line += fmt::format("{}{:.9g} {:.9g} {}", k == 0 ? "" : " ", xy.x() + 0.5, xy.y() + 0.5, id < 0 ? -1 : id + 1);
      }
      out << line << "\n";
    }
  }
  std::ostream& out = points_file.stream();
  out << "# 3D point list with one line of data per point:\n"
         "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
      << fmt::format("# Number of points: {}, mean track length: {}\n", points.size(),
                     points.empty() ? 0.0 : static_cast<double>(observations) / points.size());
  for (const ColmapPoint3D& point : points) {
    std::string line = fmt::format("{} {:.17g} {:.17g} {:.17g} {} {} {} {:.9g}", point.point3D_id + 1, point.xyz.x(),
                                   point.xyz.y(), point.xyz.z(), point.color[0], point.color[1], point.color[2],
                                   point.error);
    for (const auto& [image_id, index] : point.track) line += fmt::format(" {} {}", image_id + 1, index);
    out << line << "\n";
  }
  cameras_file.Commit();
  images_file.Commit();
  points_file.Commit();
}

int ColmapModelNumParams(int model, const std::string& source) {
  switch (model) {
    case 0: return 3;  // SIMPLE_PINHOLE f cx cy
    case 1: return 4;  // PINHOLE fx fy cx cy
    case 2: return 4;  // SIMPLE_RADIAL f cx cy k
    case 3: return 5;  // RADIAL f cx cy k1 k2
    case 4: return 8;  // OPENCV fx fy cx cy k1 k2 p1 p2
    default:
      G3AR_THROW_ARG("{}: camera model {} is not one g3ar reads (SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, "
                     "RADIAL, OPENCV)", source, model);
  }
}

Camera CameraFromColmap(uint32_t colmap_id, int model, int width, int height, const std::vector<double>& p) {
  G3AR_CHECK_ARG(static_cast<int>(p.size()) == ColmapModelNumParams(model, "COLMAP camera"),
                 "COLMAP camera {}: model {} takes {} parameters, got {}", colmap_id, model,
                 ColmapModelNumParams(model, "COLMAP camera"), p.size());
  G3AR_CHECK_ARG(colmap_id >= 1, "COLMAP camera ids start at 1, got {}", colmap_id);
  Camera camera;
  camera.camera_id = colmap_id - 1;
  camera.width = width;
  camera.height = height;
  camera.convention = PixelConvention::kHalfCenters;
  if (model == 1 || model == 4) {
    camera.fx = p[0];
    camera.fy = p[1];
    camera.cx = p[2];
    camera.cy = p[3];
    if (model == 4) {
      camera.k1 = p[4];
      camera.k2 = p[5];
    }
  } else {
    camera.fx = camera.fy = p[0];
    camera.cx = p[1];
    camera.cy = p[2];
    if (model >= 2) camera.k1 = p[3];
    if (model == 3) camera.k2 = p[4];
  }
  return camera.WithConvention(PixelConvention::kIntegerCenters);
}

namespace {

// The data lines of a COLMAP text file (comments and, unless kept, empty lines dropped), with
// their line numbers.
std::vector<std::pair<size_t, std::string>> DataLines(const std::filesystem::path& path, bool keep_empty) {
  std::ifstream in(path);
  G3AR_CHECK_ARG(in.good(), "cannot read {}", path.string());
  std::vector<std::pair<size_t, std::string>> lines;
  std::string line;
  for (size_t number = 1; std::getline(in, line); ++number) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (!line.empty() && line[0] == '#') continue;
    if (line.empty() && !keep_empty) continue;
    lines.emplace_back(number, line);
  }
  return lines;
}

// A POINTS2D line: empty, or numbers only (x y point3D_id triples); a pose line ends in a name.
bool IsPointsLine(const std::string& line) {
  std::istringstream fields(line);
  std::string token;
  while (fields >> token) {
    char* end = nullptr;
    std::strtod(token.c_str(), &end);
    if (end == token.c_str() || *end != '\0') return false;
  }
  return true;
}

int ColmapModelId(const std::string& name, const std::string& where) {
  for (int k = 0; k < 5; ++k) {
    if (name == ColmapModelName(k)) return k;
  }
  G3AR_THROW_ARG("{}: camera model {} is not one g3ar reads (SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, "
                 "OPENCV)", where, name);
}

}  // namespace

ColmapModel ReadColmapTextModel(const std::filesystem::path& folder) {
  ColmapModel model;
  const std::filesystem::path cameras_path = folder / "cameras.txt";
  for (const auto& [number, line] : DataLines(cameras_path, false)) {
    const std::string where = fmt::format("{}:{}", cameras_path.string(), number);
    std::istringstream fields(line);
    uint32_t id = 0;
    std::string name;
    int width = 0, height = 0;
    fields >> id >> name >> width >> height;
    G3AR_CHECK_ARG(!fields.fail(), "{}: expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]", where);
    const int kind = ColmapModelId(name, where);
    std::vector<double> params(ColmapModelNumParams(kind, where));
    for (double& value : params) fields >> value;
    G3AR_CHECK_ARG(!fields.fail(), "{}: {} needs {} parameters", where, name, params.size());
    model.cameras.push_back(CameraFromColmap(id, kind, width, height, params));
  }
  const std::filesystem::path images_path = folder / "images.txt";
  // Two lines per image: the pose line, then the (possibly empty) 2-D points line.
  const auto lines = DataLines(images_path, true);
  for (size_t k = 0; k < lines.size(); ++k) {
    const auto& [number, line] = lines[k];
    if (line.empty()) continue;
    const std::string where = fmt::format("{}:{}", images_path.string(), number);
    std::istringstream fields(line);
    uint32_t id = 0, camera_id = 0;
    Eigen::Vector4d q;
    Eigen::Vector3d t;
    fields >> id >> q[0] >> q[1] >> q[2] >> q[3] >> t[0] >> t[1] >> t[2] >> camera_id;
    std::string name;
    std::getline(fields >> std::ws, name);
    G3AR_CHECK_ARG(!fields.fail() && !name.empty() && id >= 1 && camera_id >= 1,
                   "{}: expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME", where);
    G3AR_CHECK_ARG(q.allFinite() && q.norm() > 0.5 && t.allFinite(), "{}: pose is not finite or not a rotation", where);
    ColmapImage image;
    image.image_id = id - 1;
    image.camera_id = camera_id - 1;
    image.name = name;
    image.cam_from_world = Rigid3d(QuaternionFromWxyz(q.normalized()), t);
    if (k + 1 < lines.size() && IsPointsLine(lines[k + 1].second)) {
      ++k;
      std::istringstream points(lines[k].second);
      double x = 0, y = 0;
      int64_t point3D_id = 0;
      while (points >> x >> y >> point3D_id) {
        image.points2D.emplace_back(x - 0.5, y - 0.5);
        image.point3D_ids.push_back(point3D_id < 0 ? -1 : point3D_id - 1);
      }
      G3AR_CHECK_ARG(points.eof(), "{}:{}: expected POINTS2D[] as (X, Y, POINT3D_ID)", images_path.string(),
                     lines[k].first);
    }
    model.images.push_back(std::move(image));
  }
  const std::filesystem::path points_path = folder / "points3D.txt";
  if (std::filesystem::exists(points_path)) {
    for (const auto& [number, line] : DataLines(points_path, false)) {
      std::istringstream fields(line);
      ColmapPoint3D point;
      uint64_t id = 0;
      int rgb[3] = {0, 0, 0};
      fields >> id >> point.xyz.x() >> point.xyz.y() >> point.xyz.z() >> rgb[0] >> rgb[1] >> rgb[2] >> point.error;
      G3AR_CHECK_ARG(!fields.fail() && id >= 1, "{}:{}: expected POINT3D_ID X Y Z R G B ERROR TRACK[]",
                     points_path.string(), number);
      point.point3D_id = id - 1;
      for (int c = 0; c < 3; ++c) point.color[c] = static_cast<uint8_t>(std::clamp(rgb[c], 0, 255));
      uint32_t image_id = 0, index = 0;
      while (fields >> image_id >> index) point.track.emplace_back(image_id - 1, index);
      G3AR_CHECK_ARG(fields.eof(), "{}:{}: expected TRACK[] as (IMAGE_ID, POINT2D_IDX)", points_path.string(), number);
      model.points.push_back(std::move(point));
    }
  }
  model.num_points = model.points.size();
  return model;
}

}  // namespace g3ar
