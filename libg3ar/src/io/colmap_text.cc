#include "g3ar/io/colmap_text.h"

#include <fstream>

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

}  // namespace g3ar
