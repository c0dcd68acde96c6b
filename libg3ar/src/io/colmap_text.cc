#include "g3ar/io/colmap_text.h"

#include <cstdlib>
#include <fstream>
#include <sstream>

#include <fmt/format.h>
#include <fmt/os.h>

#include "g3ar/core/error.h"

namespace g3ar {

void WriteColmapTextModel(const std::filesystem::path& folder, const std::vector<Camera>& cameras,
                          const std::vector<ColmapImage>& images) {
  std::filesystem::create_directories(folder);
  {
    std::ofstream out(folder / "cameras.txt");
    out << "# Camera list with one line of data per camera:\n"
           "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
        << "# Number of cameras: " << cameras.size() << "\n";
    for (const Camera& camera : cameras) {
      camera.Check();
      const Camera c = camera.WithConvention(PixelConvention::kHalfCenters);
      if (c.HasDistortion()) {
        out << fmt::format("{} OPENCV {} {} {:.17g} {:.17g} {:.17g} {:.17g} {:.17g} {:.17g} 0 0\n",
                           c.camera_id + 1, c.width, c.height, c.fx, c.fy, c.cx, c.cy, c.k1, c.k2);
      } else {
        out << fmt::format("{} PINHOLE {} {} {:.17g} {:.17g} {:.17g} {:.17g}\n", c.camera_id + 1,
                           c.width, c.height, c.fx, c.fy, c.cx, c.cy);
      }
    }
    if (!out) G3AR_THROW_RUNTIME("writing {} failed", (folder / "cameras.txt").string());
  }
  {
    std::ofstream out(folder / "images.txt");
    out << "# Image list with two lines of data per image:\n"
           "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
           "#   POINTS2D[] as (X, Y, POINT3D_ID)\n"
        << "# Number of images: " << images.size() << "\n";
    for (const ColmapImage& image : images) {
      G3AR_CHECK_ARG(image.name.find_first_of(" \n") == std::string::npos,
                     "COLMAP image names cannot hold spaces or newlines: '{}'", image.name);
      const Eigen::Vector4d q = QuaternionToWxyz(image.cam_from_world.rotation);
      const Eigen::Vector3d& t = image.cam_from_world.translation;
      out << fmt::format("{} {:.17g} {:.17g} {:.17g} {:.17g} {:.17g} {:.17g} {:.17g} {} {}\n\n",
                         image.image_id + 1, q[0], q[1], q[2], q[3], t[0], t[1], t[2],
                         image.camera_id + 1, image.name);
    }
    if (!out) G3AR_THROW_RUNTIME("writing {} failed", (folder / "images.txt").string());
  }
  std::ofstream out(folder / "points3D.txt");
  out << "# 3D point list with one line of data per point:\n"
         "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
         "# Number of points: 0, mean track length: 0\n";
  if (!out) G3AR_THROW_RUNTIME("writing {} failed", (folder / "points3D.txt").string());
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
  static const char* const kNames[] = {"SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV"};
  for (int k = 0; k < 5; ++k) {
    if (name == kNames[k]) return k;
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
    model.images.push_back(image);
    if (k + 1 < lines.size() && IsPointsLine(lines[k + 1].second)) ++k;
  }
  const std::filesystem::path points_path = folder / "points3D.txt";
  if (std::filesystem::exists(points_path)) model.num_points = DataLines(points_path, false).size();
  return model;
}

}  // namespace g3ar
