// A 2.5-D synthetic city: terrain height field with roads and fields painted on it, buildings
// (walls with windows, flat or gabled roofs), trees; triangles with procedural, band-limited
// textures that give SIFT-class features in nadir and oblique views. Deterministic by seed.
// World frame: local ENU metres (x east, y north, z up), the surveyed area centred on the origin.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include <Eigen/Core>

namespace g3ar {

enum class SurfaceMaterial : uint8_t { kGround = 0, kRoof = 1, kFacade = 2, kTree = 3 };

struct SceneOptions {
  double size_x = 400.0, size_y = 400.0;  // surveyed area (metres)
  double margin = 250.0;                  // terrain beyond it, seen by oblique views
  double terrain_resolution = 5.0;        // grid step (metres)
  double terrain_amplitude = 6.0;         // metres
  double block_size = 90.0;               // road grid spacing (metres)
  double road_width = 10.0;               // metres; trees keep off the roads
  double building_density = 0.7;          // expected buildings per block quarter (0..1)
  // Building heights (metres above the ground), drawn log-uniformly between the two.
  double min_building_height = 6.0, max_building_height = 35.0;
  double gabled_roof_fraction = 0.4;      // share of buildings with a gabled roof (others flat)
  double trees_per_hectare = 25.0;        // over the surveyed area and its margin
  uint64_t seed = 0;                      // seeds terrain, buildings and trees
  void Check() const;
};

struct SceneTriangle {
  uint32_t v0, v1, v2;
  SurfaceMaterial material;
  uint32_t object;  // building / tree index (0 = terrain), varies the texture per object
};

class Scene {
 public:
  static Scene Generate(const SceneOptions& options);

  const SceneOptions& options() const { return options_; }
  const std::vector<Eigen::Vector3d>& vertices() const { return vertices_; }
  const std::vector<SceneTriangle>& triangles() const { return triangles_; }
  const Eigen::Vector3d& normal(size_t triangle) const { return normals_[triangle]; }

  double TerrainHeight(double x, double y) const;
  // Shaded colour (RGB in [0, 1]) of the surface point `p` on `triangle`, with texture detail
  // finer than `footprint` metres filtered out (the band limit that keeps renders alias-free).
  // Lighting is Lambertian from a fixed sun: view-independent, so colours match across views.
  Eigen::Vector3f Color(const Eigen::Vector3d& p, size_t triangle, double footprint) const;

  // First intersection of a ray with the mesh (brute force over all triangles, for checks and
  // tests): distance along the unit `direction`, or a negative value when it hits nothing.
  double RayCast(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction,
                 size_t* triangle = nullptr) const;

  // Points on the surfaces of the surveyed area, about `spacing` metres apart, with colour; with
  // `also`, the margin's triangles whose centroid it accepts too (what the cameras see of it).
  void SamplePoints(double spacing, std::vector<Eigen::Vector3d>* points, std::vector<Eigen::Vector3f>* colors,
                    const std::function<bool(const Eigen::Vector3d&)>& also = {}) const;

 private:
  void AddTerrain();
  void AddBuildings();
  void AddTrees();
  uint32_t AddVertex(const Eigen::Vector3d& v);
  void AddTriangle(uint32_t a, uint32_t b, uint32_t c, SurfaceMaterial material, uint32_t object);
  void AddQuad(uint32_t a, uint32_t b, uint32_t c, uint32_t d, SurfaceMaterial material,
               uint32_t object);

  SceneOptions options_;
  std::vector<Eigen::Vector3d> vertices_;
  std::vector<SceneTriangle> triangles_;
  std::vector<Eigen::Vector3d> normals_;
  std::vector<double> terrain_phases_;
  std::vector<Eigen::Vector4d> building_footprints_;  // x0, y0, x1, y1
};

}  // namespace g3ar
