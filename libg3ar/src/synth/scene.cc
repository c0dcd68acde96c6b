#include "g3ar/synth/scene.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Geometry>

#include "g3ar/core/error.h"
#include "g3ar/core/random.h"

namespace g3ar {
namespace {

uint64_t Hash(int64_t x, int64_t y, uint64_t salt) {
  uint64_t h = static_cast<uint64_t>(x) * 0x9E3779B97F4A7C15ull ^
               static_cast<uint64_t>(y) * 0xC2B2AE3D27D4EB4Full ^ salt * 0x165667B19E3779F9ull;
  h ^= h >> 29;
  h *= 0xBF58476D1CE4E5B9ull;
  h ^= h >> 32;
  return h;
}

double Hash01(int64_t x, int64_t y, uint64_t salt) {
  return static_cast<double>(Hash(x, y, salt) >> 11) * 0x1.0p-53;
}

// Value noise in [0, 1] with smooth (quintic) interpolation, unit lattice.
double ValueNoise(double x, double y, uint64_t salt) {
  const double fx = std::floor(x), fy = std::floor(y);
  const int64_t ix = static_cast<int64_t>(fx), iy = static_cast<int64_t>(fy);
  const double tx = x - fx, ty = y - fy;
  const double sx = tx * tx * tx * (tx * (tx * 6 - 15) + 10);
  const double sy = ty * ty * ty * (ty * (ty * 6 - 15) + 10);
  const double a = Hash01(ix, iy, salt), b = Hash01(ix + 1, iy, salt);
  const double c = Hash01(ix, iy + 1, salt), d = Hash01(ix + 1, iy + 1, salt);
  return (a + (b - a) * sx) + ((c + (d - c) * sx) - (a + (b - a) * sx)) * sy;
}

// Band-limited fractal noise in about [-1, 1]: octaves from `largest` down to `smallest`
// wavelength (metres), each faded out as its wavelength approaches 4x the footprint.
double Fbm(double x, double y, double largest, double smallest, double footprint, uint64_t salt) {
  double sum = 0, norm = 0, amplitude = 1.0;
  int octave = 0;
  bool visible = true;
  for (double wavelength = largest; wavelength >= smallest; wavelength *= 0.5, ++octave) {
    norm += amplitude;
    const double fade = visible ? std::clamp(wavelength / (4.0 * footprint) - 1.0, 0.0, 1.0) : 0.0;
    if (fade > 0) {
      sum += amplitude * fade *
             (2.0 * ValueNoise(x / wavelength + 17.3 * octave, y / wavelength - 9.1 * octave,
                               salt + octave) -
              1.0);
    } else {
      visible = false;  // every finer octave is filtered out too
    }
    amplitude *= 0.62;
  }
  return norm > 0 ? sum / norm : 0.0;
}

// Box-filtered periodic pulse: fraction of [x - w/2, x + w/2] inside pulses of length duty*period
// that start at multiples of period. w <= 0 gives the unfiltered pulse.
double FilteredPulse(double x, double period, double duty, double width) {
  const double on = duty * period;
  const auto antiderivative = [&](double t) {
    const double cycles = std::floor(t / period);
    return cycles * on + std::min(t - cycles * period, on);
  };
  if (width <= 1e-9) return (x - std::floor(x / period) * period) < on ? 1.0 : 0.0;
  return (antiderivative(x + 0.5 * width) - antiderivative(x - 0.5 * width)) / width;
}

// Random discs on a grid of `cell`-metre cells (one chance per cell, disc inside its cell), with
// box-filtered edges: the coverage in [0, 1] and, through `shade`, a random value per disc.
double Spots(double x, double y, double cell, double probability, double footprint, uint64_t salt,
             double* shade) {
  const double cx = std::floor(x / cell), cy = std::floor(y / cell);
  const uint64_t h = Hash(static_cast<int64_t>(cx), static_cast<int64_t>(cy), salt);
  *shade = static_cast<double>((h >> 40) & 0xFFFF) / 65535.0;
  if (static_cast<double>(h & 0xFFFF) / 65535.0 > probability) return 0.0;
  const double radius = cell * (0.18 + 0.22 * static_cast<double>((h >> 16) & 0xFF) / 255.0);
  const double px = (cx + 0.5) * cell + (cell * 0.5 - radius) * (static_cast<double>((h >> 24) & 0xFF) / 127.5 - 1.0);
  const double py = (cy + 0.5) * cell + (cell * 0.5 - radius) * (static_cast<double>((h >> 32) & 0xFF) / 127.5 - 1.0);
  const double distance = std::hypot(x - px, y - py);
  const double coverage = std::clamp((radius - distance) / footprint + 0.5, 0.0, 1.0);
  // Discs far below the footprint fade to their mean contribution.
  return coverage * std::clamp(radius / footprint, 0.0, 1.0);
}

// Two layers of light and dark spots: the non-repeating detail SIFT needs.
double Clutter(double x, double y, double footprint, uint64_t salt) {
  double shade_a = 0, shade_b = 0;
  const double a = Spots(x, y, 3.1, 0.55, footprint, salt, &shade_a);
  const double b = Spots(x + 0.37, y - 0.71, 1.3, 0.45, footprint, salt + 1, &shade_b);
  return a * (2.0 * shade_a - 1.0) + 0.7 * b * (2.0 * shade_b - 1.0);
}

Eigen::Vector3f Mix(const Eigen::Vector3f& a, const Eigen::Vector3f& b, double t) {
  return a + static_cast<float>(std::clamp(t, 0.0, 1.0)) * (b - a);
}

Eigen::Vector3f Palette(uint64_t hash, const std::vector<Eigen::Vector3f>& colors) {
  return colors[hash % colors.size()];
}

const Eigen::Vector3d kSun = Eigen::Vector3d(-0.45, -0.35, 0.82).normalized();

}  // namespace

void SceneOptions::Check() const {
  G3AR_CHECK_ARG(size_x > 0 && size_y > 0 && margin >= 0, "scene size must be positive");
  G3AR_CHECK_ARG(terrain_resolution > 0.5, "terrain_resolution must be > 0.5 m, got {}",
                 terrain_resolution);
  G3AR_CHECK_ARG(block_size > 2 * road_width && road_width > 0,
                 "block_size ({}) must exceed twice road_width ({})", block_size, road_width);
  G3AR_CHECK_ARG(min_building_height > 0 && max_building_height >= min_building_height,
                 "building heights must satisfy 0 < min <= max");
  G3AR_CHECK_ARG(building_density >= 0 && building_density <= 1 && gabled_roof_fraction >= 0 &&
                     gabled_roof_fraction <= 1 && trees_per_hectare >= 0,
                 "densities and fractions must be in range");
}

Scene Scene::Generate(const SceneOptions& options) {
  options.Check();
  Scene scene;
  scene.options_ = options;
  SeededRandom rng(options.seed);
  for (int k = 0; k < 12; ++k) scene.terrain_phases_.push_back(rng.Uniform(0.0, 2.0 * M_PI));
  scene.AddTerrain();
  scene.AddBuildings();
  scene.AddTrees();
  return scene;
}

double Scene::TerrainHeight(double x, double y) const {
  static constexpr double kWavelengths[4] = {310.0, 170.0, 95.0, 53.0};
  static constexpr double kWeights[4] = {1.0, 0.55, 0.3, 0.15};
  double h = 0;
  for (int k = 0; k < 4; ++k) {
    const double angle = terrain_phases_[8 + k];
    const double u = x * std::cos(angle) + y * std::sin(angle);
    h += kWeights[k] * std::sin(2 * M_PI * u / kWavelengths[k] + terrain_phases_[k]) *
         std::cos(2 * M_PI * (y * std::cos(angle) - x * std::sin(angle)) / (1.7 * kWavelengths[k]) +
                  terrain_phases_[4 + k]);
  }
  return options_.terrain_amplitude * h / 2.0;
}

uint32_t Scene::AddVertex(const Eigen::Vector3d& v) {
  vertices_.push_back(v);
  return static_cast<uint32_t>(vertices_.size() - 1);
}

void Scene::AddTriangle(uint32_t a, uint32_t b, uint32_t c, SurfaceMaterial material,
                        uint32_t object) {
  const Eigen::Vector3d n = (vertices_[b] - vertices_[a]).cross(vertices_[c] - vertices_[a]);
  if (n.norm() < 1e-12) return;
  triangles_.push_back({a, b, c, material, object});
  normals_.push_back(n.normalized());
}

void Scene::AddQuad(uint32_t a, uint32_t b, uint32_t c, uint32_t d, SurfaceMaterial material,
                    uint32_t object) {
  AddTriangle(a, b, c, material, object);
  AddTriangle(a, c, d, material, object);
}

void Scene::AddTerrain() {
  const double half_x = 0.5 * options_.size_x + options_.margin;
  const double half_y = 0.5 * options_.size_y + options_.margin;
  const int nx = static_cast<int>(std::ceil(2 * half_x / options_.terrain_resolution));
  const int ny = static_cast<int>(std::ceil(2 * half_y / options_.terrain_resolution));
  const uint32_t first = static_cast<uint32_t>(vertices_.size());
  for (int j = 0; j <= ny; ++j) {
    for (int i = 0; i <= nx; ++i) {
      const double x = -half_x + 2 * half_x * i / nx, y = -half_y + 2 * half_y * j / ny;
      AddVertex(Eigen::Vector3d(x, y, TerrainHeight(x, y)));
    }
  }
  const auto index = [&](int i, int j) { return first + static_cast<uint32_t>(j * (nx + 1) + i); };
  for (int j = 0; j < ny; ++j) {
    for (int i = 0; i < nx; ++i) {
      AddQuad(index(i, j), index(i + 1, j), index(i + 1, j + 1), index(i, j + 1),
              SurfaceMaterial::kGround, 0);
    }
  }
}

void Scene::AddBuildings() {
  SeededRandom rng(options_.seed * 31 + 7);
  const double block = options_.block_size, road = options_.road_width;
  const double half_x = 0.5 * options_.size_x + options_.margin - 40.0;
  const double half_y = 0.5 * options_.size_y + options_.margin - 40.0;
  uint32_t object = 1;
  for (double bx = std::floor(-half_x / block) * block; bx < half_x; bx += block) {
    for (double by = std::floor(-half_y / block) * block; by < half_y; by += block) {
      // Four lots per block, inside the roads.
      const double inner = 0.5 * (block - road);
      for (int lot = 0; lot < 4; ++lot) {
        if (rng.Uniform() > options_.building_density) continue;
        const double lot_x = bx + 0.5 * road + (lot % 2) * inner;
        const double lot_y = by + 0.5 * road + (lot / 2) * inner;
        const double width = rng.Uniform(0.45, 0.8) * inner, depth = rng.Uniform(0.45, 0.8) * inner;
        const double x0 = lot_x + rng.Uniform(3.0, std::max(3.5, inner - width - 3.0));
        const double y0 = lot_y + rng.Uniform(3.0, std::max(3.5, inner - depth - 3.0));
        const double x1 = x0 + width, y1 = y0 + depth;
        if (x1 > half_x || y1 > half_y || x0 < -half_x || y0 < -half_y) continue;
        const double height = options_.min_building_height *
                              std::pow(options_.max_building_height / options_.min_building_height,
                                       rng.Uniform());
        double base = std::numeric_limits<double>::infinity();
        for (double x : {x0, x1}) {
          for (double y : {y0, y1}) base = std::min(base, TerrainHeight(x, y));
        }
        base -= 1.0;
        building_footprints_.emplace_back(x0, y0, x1, y1);
        const double top = base + 1.0 + height;
        const uint32_t b00 = AddVertex({x0, y0, base}), b10 = AddVertex({x1, y0, base});
        const uint32_t b11 = AddVertex({x1, y1, base}), b01 = AddVertex({x0, y1, base});
        const uint32_t t00 = AddVertex({x0, y0, top}), t10 = AddVertex({x1, y0, top});
        const uint32_t t11 = AddVertex({x1, y1, top}), t01 = AddVertex({x0, y1, top});
        AddQuad(b00, b10, t10, t00, SurfaceMaterial::kFacade, object);  // south
        AddQuad(b10, b11, t11, t10, SurfaceMaterial::kFacade, object);  // east
        AddQuad(b11, b01, t01, t11, SurfaceMaterial::kFacade, object);  // north
        AddQuad(b01, b00, t00, t01, SurfaceMaterial::kFacade, object);  // west
        if (rng.Uniform() < options_.gabled_roof_fraction) {
          // Ridge along the longer side.
          const double ridge = top + 0.35 * std::min(width, depth);
          if (width >= depth) {
            const double ym = 0.5 * (y0 + y1);
            const uint32_t r0 = AddVertex({x0, ym, ridge}), r1 = AddVertex({x1, ym, ridge});
            AddQuad(t00, t10, r1, r0, SurfaceMaterial::kRoof, object);
            AddQuad(t11, t01, r0, r1, SurfaceMaterial::kRoof, object);
            AddTriangle(t10, t11, r1, SurfaceMaterial::kFacade, object);
            AddTriangle(t01, t00, r0, SurfaceMaterial::kFacade, object);
          } else {
            const double xm = 0.5 * (x0 + x1);
            const uint32_t r0 = AddVertex({xm, y0, ridge}), r1 = AddVertex({xm, y1, ridge});
            AddQuad(t10, t11, r1, r0, SurfaceMaterial::kRoof, object);
            AddQuad(t01, t00, r0, r1, SurfaceMaterial::kRoof, object);
            AddTriangle(t00, t10, r0, SurfaceMaterial::kFacade, object);
            AddTriangle(t11, t01, r1, SurfaceMaterial::kFacade, object);
          }
        } else {
          AddQuad(t00, t10, t11, t01, SurfaceMaterial::kRoof, object);
        }
        ++object;
      }
    }
  }
}

void Scene::AddTrees() {
  SeededRandom rng(options_.seed * 131 + 3);
  const double half_x = 0.5 * options_.size_x + options_.margin - 20.0;
  const double half_y = 0.5 * options_.size_y + options_.margin - 20.0;
  const double area_ha = 4 * half_x * half_y / 1e4;
  const int count = static_cast<int>(options_.trees_per_hectare * area_ha);
  const double block = options_.block_size;
  uint32_t object = 100000;
  for (int k = 0; k < count; ++k) {
    const double x = rng.Uniform(-half_x, half_x), y = rng.Uniform(-half_y, half_y);
    const double radius = rng.Uniform(1.8, 3.5), height = rng.Uniform(6.0, 13.0);
    const double rx = x - std::round(x / block) * block, ry = y - std::round(y / block) * block;
    if (std::abs(rx) < 0.5 * options_.road_width + radius ||
        std::abs(ry) < 0.5 * options_.road_width + radius) {
      continue;
    }
    bool blocked = false;
    for (const Eigen::Vector4d& f : building_footprints_) {
      if (x > f[0] - radius - 1 && x < f[2] + radius + 1 && y > f[1] - radius - 1 &&
          y < f[3] + radius + 1) {
        blocked = true;
        break;
      }
    }
    if (blocked) continue;
    const double ground = TerrainHeight(x, y);
    const uint32_t apex = AddVertex({x, y, ground + height});
    constexpr int kSides = 7;
    std::vector<uint32_t> ring;
    const double start = rng.Uniform(0.0, 2 * M_PI);
    for (int s = 0; s < kSides; ++s) {
      const double a = start + 2 * M_PI * s / kSides;
      ring.push_back(AddVertex({x + radius * std::cos(a), y + radius * std::sin(a),
                                ground + 0.25 * height}));
    }
    for (int s = 0; s < kSides; ++s) {
      AddTriangle(ring[s], ring[(s + 1) % kSides], apex, SurfaceMaterial::kTree, object);
    }
    ++object;
  }
}

Eigen::Vector3f Scene::Color(const Eigen::Vector3d& p, size_t triangle, double footprint) const {
  const SceneTriangle& t = triangles_[triangle];
  const Eigen::Vector3d& n = normals_[triangle];
  const uint64_t seed = options_.seed;
  const double w = std::max(footprint, 1e-3);
  Eigen::Vector3f albedo = Eigen::Vector3f::Zero();
  switch (t.material) {
    case SurfaceMaterial::kGround: {
      const double block = options_.block_size, half_road = 0.5 * options_.road_width;
      const double rx = p.x() - std::round(p.x() / block) * block;
      const double ry = p.y() - std::round(p.y() / block) * block;
      const double road_distance = std::min(std::abs(rx), std::abs(ry));
      const int64_t cell_x = static_cast<int64_t>(std::floor(p.x() / (0.5 * block)));
      const int64_t cell_y = static_cast<int64_t>(std::floor(p.y() / (0.5 * block)));
      const uint64_t lot = Hash(cell_x, cell_y, seed + 11);
      // Roads: asphalt with kerbs and a dashed centre line; only what is seen is evaluated.
      const double road_edge = std::clamp((half_road - road_distance) / w + 0.5, 0.0, 1.0);
      Eigen::Vector3f ground = Eigen::Vector3f::Zero(), asphalt = Eigen::Vector3f::Zero();
      if (road_edge < 1.0) {
        switch (lot % 4) {
          case 0: {  // crop field with rows
            const double angle = (lot >> 8) % 2 ? 0.0 : M_PI / 2;
            const double along = p.x() * std::cos(angle) + p.y() * std::sin(angle);
            const double rows = FilteredPulse(along, 2.5, 0.45, w);
            const Eigen::Vector3f base = Palette(lot >> 16, {{0.55f, 0.62f, 0.25f}, {0.72f, 0.64f, 0.33f},
                                                             {0.45f, 0.38f, 0.25f}});
            ground = Mix(base, 0.7f * base, rows);
            break;
          }
          case 1:  // parking / plaza with a marking grid
            ground = Mix(Eigen::Vector3f(0.42f, 0.42f, 0.44f), Eigen::Vector3f(0.85f, 0.85f, 0.82f),
                         FilteredPulse(p.x(), 5.0, 0.06, w) * (1.0 - FilteredPulse(p.y(), 12.0, 0.15, w)));
            break;
          default:  // grass with patches
            ground = Mix(Eigen::Vector3f(0.30f, 0.48f, 0.20f), Eigen::Vector3f(0.48f, 0.52f, 0.28f),
                         0.5 + Fbm(p.x(), p.y(), 40.0, 2.0, w, seed + 5));
            break;
        }
        ground *= static_cast<float>(1.0 + 0.45 * Fbm(p.x(), p.y(), 24.0, 0.15, w, seed + 1) +
                                     0.45 * Clutter(p.x(), p.y(), w, seed + 2));
      }
      if (road_edge > 0.0) {
        asphalt = Eigen::Vector3f::Constant(0.33f) *
                  static_cast<float>(1.0 + 0.25 * Fbm(p.x(), p.y(), 8.0, 0.1, w, seed + 3));
        const double along_road = std::abs(rx) < std::abs(ry) ? p.y() : p.x();
        const double line = std::clamp((0.12 - road_distance) / w + 0.5, 0.0, 1.0) *
                            FilteredPulse(along_road, 6.0, 0.5, w);
        asphalt = Mix(asphalt, Eigen::Vector3f(0.92f, 0.92f, 0.88f), line);
        // Parked and moving cars: random colours in 6 m slots along the lanes.
        const double across_road = std::abs(rx) < std::abs(ry) ? rx : ry;
        const double slot = std::floor(along_road / 6.0);
        const int lane = across_road > 0 ? 1 : 0;
        const uint64_t car = Hash(static_cast<int64_t>(slot), lane * 7919 + static_cast<int64_t>(std::floor(
                                      (std::abs(rx) < std::abs(ry) ? p.x() : p.y()) / block)), seed + 51);
        if ((car & 0xFF) < 90) {
          const double car_along = along_road - (slot + 0.5) * 6.0;
          const double car_across = std::abs(across_road) - 0.25 * options_.road_width;
          const double inside = std::clamp((2.2 - std::abs(car_along)) / w + 0.5, 0.0, 1.0) *
                                std::clamp((0.9 - std::abs(car_across)) / w + 0.5, 0.0, 1.0);
          const Eigen::Vector3f paint = Palette(car >> 8, {{0.75f, 0.1f, 0.1f}, {0.1f, 0.2f, 0.6f},
                                                           {0.9f, 0.9f, 0.9f}, {0.08f, 0.08f, 0.08f},
                                                           {0.6f, 0.6f, 0.62f}, {0.85f, 0.7f, 0.1f}});
          asphalt = Mix(asphalt, paint, inside);
        }
        asphalt *= static_cast<float>(1.0 + 0.25 * Clutter(p.x(), p.y(), w, seed + 4));
      }
      albedo = Mix(ground, asphalt, road_edge);
      break;
    }
    case SurfaceMaterial::kRoof: {
      const uint64_t h = Hash(t.object, 0, seed + 21);
      const Eigen::Vector3f base = Palette(h, {{0.62f, 0.25f, 0.18f}, {0.35f, 0.36f, 0.40f},
                                               {0.50f, 0.42f, 0.35f}, {0.72f, 0.72f, 0.70f},
                                               {0.25f, 0.30f, 0.28f}});
      const double tiles = FilteredPulse(p.x() + p.y() * 0.31, 0.9, 0.5, w) *
                           FilteredPulse(p.y() - p.x() * 0.17, 1.7, 0.8, w);
      albedo = Mix(base, 0.75f * base, tiles) *
               static_cast<float>(1.0 + 0.3 * Fbm(p.x(), p.y(), 6.0, 0.2, w, seed + 23 + t.object));
      // Rooftop units and skylights.
      const double units = FilteredPulse(p.x(), 7.3, 0.22, w) * FilteredPulse(p.y(), 5.1, 0.3, w);
      albedo = Mix(albedo, Eigen::Vector3f(0.85f, 0.85f, 0.8f), units * ((h >> 12) % 2));
      albedo *= static_cast<float>(1.0 + 0.4 * Clutter(p.x(), p.y(), w, seed + 25 + t.object));
      break;
    }
    case SurfaceMaterial::kFacade: {
      const uint64_t h = Hash(t.object, 1, seed + 31);
      const Eigen::Vector3f base = Palette(h, {{0.85f, 0.80f, 0.70f}, {0.70f, 0.70f, 0.72f},
                                               {0.78f, 0.62f, 0.48f}, {0.92f, 0.92f, 0.90f}});
      const double along = std::abs(n.x()) > std::abs(n.y()) ? p.y() : p.x();
      const double window = FilteredPulse(along + 0.7, 3.2, 0.55, w) *
                            FilteredPulse(p.z() + 0.4, 3.3, 0.5, w);
      const uint64_t pane = Hash(static_cast<int64_t>(std::floor((along + 0.7) / 3.2)),
                                 static_cast<int64_t>(std::floor((p.z() + 0.4) / 3.3)), seed + 35 + t.object);
      const float lit = 0.12f + 0.55f * static_cast<float>(pane & 0xFF) / 255.0f;
      albedo = Mix(base, Eigen::Vector3f(lit, lit * 1.05f, lit * 1.2f), window) *
               static_cast<float>(1.0 + 0.2 * Fbm(along, p.z(), 4.0, 0.2, w, seed + 33 + t.object) +
                                  0.3 * Clutter(along, p.z(), w, seed + 37 + t.object));
      break;
    }
    case SurfaceMaterial::kTree: {
      const double leaves = Fbm(p.x() + p.z() * 0.7, p.y() - p.z() * 0.5, 3.0, 0.1, w, seed + 41);
      albedo = Eigen::Vector3f(0.12f, 0.30f, 0.10f) * static_cast<float>(1.0 + 0.6 * leaves);
      break;
    }
  }
  const double light = 0.42 + 0.58 * std::max(0.0, n.dot(kSun));
  return (albedo * static_cast<float>(light)).cwiseMax(0.0f).cwiseMin(1.0f);
}

double Scene::RayCast(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction,
                      size_t* hit_triangle) const {
  double best = -1;
  for (size_t k = 0; k < triangles_.size(); ++k) {
    const SceneTriangle& t = triangles_[k];
    const Eigen::Vector3d& a = vertices_[t.v0];
    const Eigen::Vector3d e1 = vertices_[t.v1] - a, e2 = vertices_[t.v2] - a;
    const Eigen::Vector3d p = direction.cross(e2);
    const double det = e1.dot(p);
    if (std::abs(det) < 1e-12) continue;
    const Eigen::Vector3d s = origin - a;
    const double u = s.dot(p) / det;
    if (u < 0 || u > 1) continue;
    const Eigen::Vector3d q = s.cross(e1);
    const double v = direction.dot(q) / det;
    if (v < 0 || u + v > 1) continue;
    const double distance = e2.dot(q) / det;
    if (distance > 1e-9 && (best < 0 || distance < best)) {
      best = distance;
      if (hit_triangle != nullptr) *hit_triangle = k;
    }
  }
  return best;
}

void Scene::SamplePoints(double spacing, std::vector<Eigen::Vector3d>* points, std::vector<Eigen::Vector3f>* colors,
                         const std::function<bool(const Eigen::Vector3d&)>& also) const {
  G3AR_CHECK_ARG(spacing > 0, "point spacing must be positive, got {}", spacing);
  points->clear();
  colors->clear();
  SeededRandom rng(options_.seed * 7 + 5);
  const double half_x = 0.5 * options_.size_x, half_y = 0.5 * options_.size_y;
  for (size_t k = 0; k < triangles_.size(); ++k) {
    const SceneTriangle& t = triangles_[k];
    const Eigen::Vector3d& a = vertices_[t.v0];
    const Eigen::Vector3d& b = vertices_[t.v1];
    const Eigen::Vector3d& c = vertices_[t.v2];
    const Eigen::Vector3d centroid = (a + b + c) / 3.0;
    const bool surveyed = std::abs(centroid.x()) <= half_x && std::abs(centroid.y()) <= half_y;
    if (!surveyed && !(also && also(centroid))) continue;
    const double area = 0.5 * (b - a).cross(c - a).norm();
    const double expected = area / (spacing * spacing);
    const int count = static_cast<int>(expected) + (rng.Uniform() < expected - std::floor(expected));
    for (int s = 0; s < count; ++s) {
      double u = rng.Uniform(), v = rng.Uniform();
      if (u + v > 1) {
        u = 1 - u;
        v = 1 - v;
      }
      const Eigen::Vector3d p = a + u * (b - a) + v * (c - a);
      points->push_back(p);
      colors->push_back(Color(p, k, spacing));
    }
  }
}

}  // namespace g3ar
