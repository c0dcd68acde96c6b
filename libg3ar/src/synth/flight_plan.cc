#include "g3ar/synth/flight_plan.h"

#include <cmath>

#include "g3ar/core/enum_names.h"
#include "g3ar/core/error.h"

namespace g3ar {
namespace {

constexpr double kDegrees = M_PI / 180.0;

// Unit horizontal direction of a compass heading (0 = north = +y, 90 = east = +x).
Eigen::Vector3d HeadingDirection(double heading_deg) {
  return {std::sin(heading_deg * kDegrees), std::cos(heading_deg * kDegrees), 0.0};
}

// Lawnmower over a rectangle: strips along `heading`, spaced `strip_spacing`, exposures every
// `step`; alternate strips run backwards. Calls emit(position, direction of travel).
template <typename Emit>
void Lawnmower(const FlightSpec& spec, double heading_deg, double strip_spacing, double step,
               Emit emit) {
  const Eigen::Vector3d along = HeadingDirection(heading_deg);
  const Eigen::Vector3d across = HeadingDirection(heading_deg + 90.0);
  // Extent of the area along and across the strips.
  const Eigen::Vector2d a2 = along.head<2>(), c2 = across.head<2>();
  const double half_along = std::abs(a2.x()) * spec.half_extent.x() + std::abs(a2.y()) * spec.half_extent.y();
  const double half_across = std::abs(c2.x()) * spec.half_extent.x() + std::abs(c2.y()) * spec.half_extent.y();
  const int strips = std::max(1, static_cast<int>(std::ceil(2 * half_across / strip_spacing)) + 1);
  const int shots = std::max(2, static_cast<int>(std::ceil(2 * half_along / step)) + 1);
  const double across_start = -0.5 * (strips - 1) * strip_spacing;
  const double along_start = -0.5 * (shots - 1) * step;
  const Eigen::Vector3d center(spec.center.x(), spec.center.y(), spec.altitude);
  for (int s = 0; s < strips; ++s) {
    const bool forward = s % 2 == 0;
    for (int k = 0; k < shots; ++k) {
      const int index = forward ? k : shots - 1 - k;
      const Eigen::Vector3d position =
          center + (across_start + s * strip_spacing) * across + (along_start + index * step) * along;
      emit(position, forward ? along : Eigen::Vector3d(-along));
    }
  }
}

}  // namespace

const char* FlightPatternName(FlightPattern pattern) {
  switch (pattern) {
    case FlightPattern::kLawnmower:
      return "lawnmower";
    case FlightPattern::kOblique:
      return "oblique";
    case FlightPattern::kOrbit:
      return "orbit";
  }
  return "unknown";
}

FlightPattern FlightPatternFromName(const std::string& name) {
  return EnumFromName(name,
                      std::array{FlightPattern::kLawnmower, FlightPattern::kOblique, FlightPattern::kOrbit},
                      &FlightPatternName, "flight pattern");
}

const char* FrameOrderName(FrameOrder order) {
  switch (order) {
    case FrameOrder::kKept:
      return "kept";
    case FrameOrder::kShuffled:
      return "shuffled";
    case FrameOrder::kDropped:
      return "dropped";
  }
  return "unknown";
}

FrameOrder FrameOrderFromName(const std::string& name) {
  return EnumFromName(name, std::array{FrameOrder::kKept, FrameOrder::kShuffled, FrameOrder::kDropped},
                      &FrameOrderName, "frame order");
}

void FlightSpec::Check() const {
  G3AR_CHECK_ARG(!name.empty(), "flight needs a name");
  G3AR_CHECK_ARG(altitude > 5, "flight '{}': altitude must exceed 5 m, got {}", name, altitude);
  G3AR_CHECK_ARG(half_extent.x() > 0 && half_extent.y() > 0, "flight '{}': empty area", name);
  G3AR_CHECK_ARG(front_overlap >= 0 && front_overlap < 0.98 && side_overlap >= 0 && side_overlap < 0.98,
                 "flight '{}': overlaps must be in [0, 0.98)", name);
  G3AR_CHECK_ARG(pitch_deg >= 0 && pitch_deg < 80, "flight '{}': pitch must be in [0, 80) deg", name);
  G3AR_CHECK_ARG(num_headings >= 1 && num_headings <= 4, "flight '{}': num_headings must be 1..4", name);
  G3AR_CHECK_ARG(orbit_radius > 0 && orbit_images >= 3, "flight '{}': bad orbit", name);
  G3AR_CHECK_ARG(speed > 0, "flight '{}': speed must be positive", name);
  G3AR_CHECK_ARG(gps_noise_horizontal >= 0 && gps_noise_vertical >= 0, "flight '{}': negative GPS noise", name);
  G3AR_CHECK_ARG(heading_noise_deg >= 0 && heading_noise_deg <= 90, "flight '{}': heading noise must be in [0, 90] deg",
                 name);
}

Rigid3d LookAlong(const Eigen::Vector3d& center, const Eigen::Vector3d& forward,
                  const Eigen::Vector3d& up_hint) {
  const Eigen::Vector3d z = forward.normalized();
  Eigen::Vector3d up = up_hint - up_hint.dot(z) * z;
  G3AR_CHECK_ARG(up.norm() > 1e-9, "LookAlong: up hint is parallel to the viewing direction");
  const Eigen::Vector3d y = -up.normalized();  // image y points down
  const Eigen::Vector3d x = y.cross(z);
  Eigen::Matrix3d world_from_cam;
  world_from_cam << x, y, z;
  return Rigid3d(Eigen::Quaterniond(world_from_cam), center).Inverse();
}

std::vector<PlannedView> PlanFlight(const FlightSpec& spec, const Camera& camera) {
  spec.Check();
  camera.Check();
  std::vector<PlannedView> views;
  // Nadir footprint of the camera at the flight altitude.
  const double footprint_across = spec.altitude * camera.width / camera.fx;
  const double footprint_along = spec.altitude * camera.height / camera.fy;
  double time = spec.start_time;
  Eigen::Vector3d last = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  const auto add = [&](const Eigen::Vector3d& position, const Rigid3d& cam_from_world) {
    if (last.allFinite()) time += (position - last).norm() / spec.speed;
    last = position;
    views.push_back({cam_from_world, time});
  };
  switch (spec.pattern) {
    case FlightPattern::kLawnmower: {
      Lawnmower(spec, spec.strip_heading_deg, footprint_across * (1 - spec.side_overlap),
                footprint_along * (1 - spec.front_overlap),
                [&](const Eigen::Vector3d& position, const Eigen::Vector3d& travel) {
                  add(position, LookAlong(position, Eigen::Vector3d(0, 0, -1), travel));
                });
      break;
    }
    case FlightPattern::kOblique: {
      // One pass per heading; the camera looks towards that heading whichever way it travels.
      const double tilt = spec.pitch_deg * kDegrees;
      const double slant = spec.altitude / std::cos(tilt);
      for (int h = 0; h < spec.num_headings; ++h) {
        const double heading = 90.0 * h;
        const Eigen::Vector3d look = std::sin(tilt) * HeadingDirection(heading) - std::cos(tilt) * Eigen::Vector3d::UnitZ();
        // Aim the footprint centre at the area: shift the track back by the look-ahead distance.
        const Eigen::Vector3d lead = spec.altitude * std::tan(tilt) * HeadingDirection(heading);
        FlightSpec shifted = spec;
        shifted.center -= lead.head<2>();
        Lawnmower(shifted, heading + 90.0, slant * camera.width / camera.fx * (1 - spec.side_overlap),
                  slant * camera.width / camera.fx * (1 - spec.front_overlap),
                  [&](const Eigen::Vector3d& position, const Eigen::Vector3d&) {
                    add(position, LookAlong(position, look, Eigen::Vector3d::UnitZ()));
                  });
      }
      break;
    }
    case FlightPattern::kOrbit: {
      const double tilt = spec.pitch_deg * kDegrees;
      const Eigen::Vector3d target(spec.center.x(), spec.center.y(), 0.0);
      for (int k = 0; k < spec.orbit_images; ++k) {
        const double angle = 2 * M_PI * k / spec.orbit_images;
        const Eigen::Vector3d position = target + Eigen::Vector3d(spec.orbit_radius * std::cos(angle),
                                                                  spec.orbit_radius * std::sin(angle),
                                                                  spec.altitude);
        const Eigen::Vector3d to_target = target - position;
        // Tilt from nadir: blend straight down with the direction to the target.
        const Eigen::Vector3d horizontal = Eigen::Vector3d(to_target.x(), to_target.y(), 0).normalized();
        const Eigen::Vector3d look = std::sin(tilt) * horizontal - std::cos(tilt) * Eigen::Vector3d::UnitZ();
        add(position, LookAlong(position, look, Eigen::Vector3d::UnitZ()));
      }
      break;
    }
  }
  return views;
}

}  // namespace g3ar
