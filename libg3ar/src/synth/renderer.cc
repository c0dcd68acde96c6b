#include "g3ar/synth/renderer.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "g3ar/core/atomic_file.h"
#include "g3ar/core/error.h"

namespace g3ar {
namespace {

struct ClipVertex {
  Eigen::Vector3d cam;  // camera coordinates
};

// Clips a triangle against z >= near; returns 0, 3 or 4 vertices (a convex polygon).
int ClipNear(const Eigen::Vector3d in[3], double near, Eigen::Vector3d out[4]) {
  int count = 0;
  for (int k = 0; k < 3; ++k) {
    const Eigen::Vector3d& a = in[k];
    const Eigen::Vector3d& b = in[(k + 1) % 3];
    const bool a_in = a.z() >= near, b_in = b.z() >= near;
    if (a_in) out[count++] = a;
    if (a_in != b_in) {
      const double t = (near - a.z()) / (b.z() - a.z());
      out[count++] = a + t * (b - a);
    }
  }
  return count;
}

// Depth (z) at which the pixel ray (x, y, 1) meets the plane of a triangle, or infinity if the
// crossing lies outside the triangle.
double RayTriangleDepth(const Eigen::Vector3d& ray, const Eigen::Vector3d& a,
                        const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  const Eigen::Vector3d e1 = b - a, e2 = c - a;
  const Eigen::Vector3d p = ray.cross(e2);
  const double det = e1.dot(p);
  if (std::abs(det) < 1e-14) return std::numeric_limits<double>::infinity();
  const Eigen::Vector3d s = -a;
  const double u = s.dot(p) / det;
  const Eigen::Vector3d q = s.cross(e1);
  const double v = ray.dot(q) / det;
  constexpr double kSlack = 1e-7;
  if (u < -kSlack || v < -kSlack || u + v > 1 + kSlack) return std::numeric_limits<double>::infinity();
  return e2.dot(q) / det;  // ray has z = 1, so the distance along it is the depth
}

}  // namespace

void RenderOptions::Check() const {
  G3AR_CHECK_ARG(supersampling >= 1 && supersampling <= 8, "supersampling must be in 1..8, got {}",
                 supersampling);
  G3AR_CHECK_ARG(near > 0, "near plane must be > 0, got {}", near);
}

RenderedView RenderView(const Scene& scene, const Camera& camera, const Rigid3d& cam_from_world,
                        const RenderOptions& options) {
  options.Check();
  camera.Check();
  const int ss = options.render_color ? options.supersampling : 1;
  const int width = camera.width, height = camera.height;
  const int sw = width * ss, sh = height * ss;
  // Sample (i, j) of the supersampled grid sits at pixel coordinate ((i + 0.5) / ss - 0.5) in
  // the integer-centre convention, so the samples of a pixel are centred on it.
  const Camera integer = camera.WithConvention(PixelConvention::kIntegerCenters);
  const double fx = integer.fx * ss, fy = integer.fy * ss;
  const double cx = (integer.cx + 0.5) * ss - 0.5, cy = (integer.cy + 0.5) * ss - 0.5;

  const auto& vertices = scene.vertices();
  const auto& triangles = scene.triangles();
  const Eigen::Matrix3d rotation = cam_from_world.rotation.toRotationMatrix();
  std::vector<Eigen::Vector3d> cam(vertices.size());
  for (size_t k = 0; k < vertices.size(); ++k) cam[k] = rotation * vertices[k] + cam_from_world.translation;

  std::vector<float> zbuffer(static_cast<size_t>(sw) * sh, std::numeric_limits<float>::infinity());
  std::vector<int32_t> ids(static_cast<size_t>(sw) * sh, -1);
  for (size_t t = 0; t < triangles.size(); ++t) {
    const Eigen::Vector3d in[3] = {cam[triangles[t].v0], cam[triangles[t].v1], cam[triangles[t].v2]};
    if (in[0].z() < options.near && in[1].z() < options.near && in[2].z() < options.near) continue;
    Eigen::Vector3d polygon[4];
    const int count = ClipNear(in, options.near, polygon);
    Eigen::Vector2d screen[4];
    double inverse_z[4];
    double min_x = 1e300, max_x = -1e300, min_y = 1e300, max_y = -1e300;
    for (int k = 0; k < count; ++k) {
      inverse_z[k] = 1.0 / polygon[k].z();
      screen[k] = {fx * polygon[k].x() * inverse_z[k] + cx, fy * polygon[k].y() * inverse_z[k] + cy};
      min_x = std::min(min_x, screen[k].x());
      max_x = std::max(max_x, screen[k].x());
      min_y = std::min(min_y, screen[k].y());
      max_y = std::max(max_y, screen[k].y());
    }
    const int x0 = std::max(0, static_cast<int>(std::ceil(min_x)));
    const int x1 = std::min(sw - 1, static_cast<int>(std::floor(max_x)));
    const int y0 = std::max(0, static_cast<int>(std::ceil(min_y)));
    const int y1 = std::min(sh - 1, static_cast<int>(std::floor(max_y)));
    if (x0 > x1 || y0 > y1) continue;
    // Fan triangulation of the clipped polygon; edge functions with barycentric 1/z.
    for (int fan = 1; fan + 1 < count; ++fan) {
      const Eigen::Vector2d& a = screen[0];
      const Eigen::Vector2d& b = screen[fan];
      const Eigen::Vector2d& c = screen[fan + 1];
      const double area = (b.x() - a.x()) * (c.y() - a.y()) - (b.y() - a.y()) * (c.x() - a.x());
      if (std::abs(area) < 1e-12) continue;
      const double inverse_area = 1.0 / area;
      const double za = inverse_z[0], zb = inverse_z[fan], zc = inverse_z[fan + 1];
      const int tx0 = std::max(x0, static_cast<int>(std::ceil(std::min({a.x(), b.x(), c.x()}))));
      const int tx1 = std::min(x1, static_cast<int>(std::floor(std::max({a.x(), b.x(), c.x()}))));
      const int ty0 = std::max(y0, static_cast<int>(std::ceil(std::min({a.y(), b.y(), c.y()}))));
      const int ty1 = std::min(y1, static_cast<int>(std::floor(std::max({a.y(), b.y(), c.y()}))));
      for (int y = ty0; y <= ty1; ++y) {
        for (int x = tx0; x <= tx1; ++x) {
          const double w0 = ((b.x() - x) * (c.y() - y) - (b.y() - y) * (c.x() - x)) * inverse_area;
          const double w1 = ((c.x() - x) * (a.y() - y) - (c.y() - y) * (a.x() - x)) * inverse_area;
          const double w2 = 1.0 - w0 - w1;
          if (w0 < 0 || w1 < 0 || w2 < 0) continue;
          const float z = static_cast<float>(1.0 / (w0 * za + w1 * zb + w2 * zc));
          const size_t index = static_cast<size_t>(y) * sw + x;
          if (z < zbuffer[index]) {
            zbuffer[index] = z;
            ids[index] = static_cast<int32_t>(t);
          }
        }
      }
    }
  }

  RenderedView view;
  view.width = width;
  view.height = height;
  view.depth = FloatRaster::Zero(height, width);
  view.triangle.setConstant(height, width, -1);
  // Depth and triangle at the pixel centres: the centre ray against each distinct triangle
  // among the pixel's samples, nearest valid crossing.
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      const Eigen::Vector3d ray((u - integer.cx) / integer.fx, (v - integer.cy) / integer.fy, 1.0);
      double best = std::numeric_limits<double>::infinity();
      int32_t best_id = -1;
      for (int j = 0; j < ss; ++j) {
        for (int i = 0; i < ss; ++i) {
          const int32_t id = ids[static_cast<size_t>(v * ss + j) * sw + u * ss + i];
          if (id < 0 || id == best_id) continue;
          const SceneTriangle& t = triangles[id];
          const double z = RayTriangleDepth(ray, cam[t.v0], cam[t.v1], cam[t.v2]);
          if (z >= options.near && z < best) {
            best = z;
            best_id = id;
          }
        }
      }
      if (best_id >= 0) {
        view.depth(v, u) = static_cast<float>(best);
        view.triangle(v, u) = best_id;
      }
    }
  }
  if (!options.render_color) return view;

  // Colour: shade every sample (world point from its depth), box-filter down.
  const Rigid3d world_from_cam = cam_from_world.Inverse();
  const Eigen::Matrix3d world_rotation = world_from_cam.rotation.toRotationMatrix();
  const Eigen::Vector3f sky(0.62f, 0.74f, 0.90f);
  view.rgb.assign(static_cast<size_t>(width) * height * 3, 0);
  const double sample_weight = 1.0 / (ss * ss);
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      // Interior pixels (every sample on the centre's triangle) are shaded once at the centre:
      // textures are already band-limited to the pixel footprint, so supersampling is needed
      // only where geometry edges cross the pixel.
      const int32_t centre = view.triangle(v, u);
      bool interior = centre >= 0;
      for (int j = 0; j < ss && interior; ++j) {
        for (int i = 0; i < ss && interior; ++i) {
          interior = ids[static_cast<size_t>(v * ss + j) * sw + u * ss + i] == centre;
        }
      }
      Eigen::Vector3f sum = Eigen::Vector3f::Zero();
      if (interior) {
        const double z = view.depth(v, u);
        const Eigen::Vector3d in_cam(z * (u - integer.cx) / integer.fx, z * (v - integer.cy) / integer.fy, z);
        sum = scene.Color(world_rotation * in_cam + world_from_cam.translation, centre, z / integer.fx);
      } else {
        for (int j = 0; j < ss; ++j) {
          for (int i = 0; i < ss; ++i) {
            const int sx = u * ss + i, sy = v * ss + j;
            const size_t index = static_cast<size_t>(sy) * sw + sx;
            if (ids[index] < 0) {
              sum += sky;
              continue;
            }
            const double z = zbuffer[index];
            const Eigen::Vector3d in_cam(z * (sx - cx) / fx, z * (sy - cy) / fy, z);
            const Eigen::Vector3d world = world_rotation * in_cam + world_from_cam.translation;
            sum += scene.Color(world, ids[index], z / integer.fx);
          }
        }
        sum *= static_cast<float>(sample_weight);
      }
      uint8_t* out = &view.rgb[(static_cast<size_t>(v) * width + u) * 3];
      for (int k = 0; k < 3; ++k) out[k] = static_cast<uint8_t>(std::lround(255.0f * std::clamp(sum[k], 0.0f, 1.0f)));
    }
  }
  return view;
}

}  // namespace g3ar

namespace g3ar {

void WriteImage(const RenderedView& view, const std::filesystem::path& path, int jpeg_quality) {
  G3AR_CHECK_ARG(view.width > 0 && view.height > 0 &&
                     view.rgb.size() == static_cast<size_t>(view.width) * view.height * 3,
                 "WriteImage needs a view rendered with colour ({}x{}, {} bytes)", view.width, view.height,
                 view.rgb.size());
  cv::Mat rgb(view.height, view.width, CV_8UC3, const_cast<uint8_t*>(view.rgb.data()));
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  std::vector<uchar> bytes;
  bool encoded = false;
  try {  // the format from the extension, as imwrite; written atomically
    encoded = cv::imencode(path.extension().string(), bgr, bytes, {cv::IMWRITE_JPEG_QUALITY, jpeg_quality});
  } catch (const cv::Exception& e) {
    G3AR_THROW_RUNTIME("cannot write {}: {}", path.string(), e.what());
  }
  if (!encoded) G3AR_THROW_RUNTIME("cannot write {}: no encoder for '{}'", path.string(), path.extension().string());
  WriteFileAtomically(path, std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()));
}

}  // namespace g3ar
