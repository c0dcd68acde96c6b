// Flight plans that look like real surveys: nadir lawnmower strips (two flights at 90 degrees
// make cross-strips), oblique strips (camera pitched 30-45 degrees, four headings), and orbits,
// each at its own altitude and overlap. A plan yields the true camera poses and timestamps.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "g3ar/core/camera.h"
#include "g3ar/core/rigid3.h"

namespace g3ar {

enum class FlightPattern { kLawnmower, kOblique, kOrbit };
const char* FlightPatternName(FlightPattern pattern);
FlightPattern FlightPatternFromName(const std::string& name);

// How the frame order of a flight reaches the dataset.
enum class FrameOrder {
  kKept,      // frames and timestamps in flight order
  kShuffled,  // frame numbers and file names permuted at random, no timestamps
  kDropped,   // no frame numbers or timestamps, file names carry no order
};
const char* FrameOrderName(FrameOrder order);
FrameOrder FrameOrderFromName(const std::string& name);

struct FlightSpec {
  std::string name = "flight";  // folder of its images under images/ (one sequence)
  FlightPattern pattern = FlightPattern::kLawnmower;  // nadir strips, oblique strips or an orbit
  // Area covered (ENU metres, centred on the origin): [-half, +half] around `center`.
  Eigen::Vector2d center = Eigen::Vector2d::Zero();
  Eigen::Vector2d half_extent = Eigen::Vector2d(150, 150);  // metres from `center` to the edges
  double altitude = 80.0;         // metres above the terrain datum (z = 0)
  double strip_heading_deg = 0;   // lawnmower / oblique strips: direction of travel (0 = north)
  double front_overlap = 0.8;     // along-track overlap of consecutive nadir footprints
  double side_overlap = 0.7;      // across-track overlap of adjacent strips
  double pitch_deg = 40;          // oblique: camera tilt from nadir; orbit: tilt from nadir
  int num_headings = 4;           // oblique: passes looking N, E, S, W (first `num_headings`)
  double orbit_radius = 120.0;    // orbit
  int orbit_images = 60;          // orbit: views around the circle
  double speed = 8.0;             // m/s, for timestamps
  double start_time = 1.7e9;      // seconds since 1970 (UTC)
  FrameOrder frame_order = FrameOrder::kKept;  // what the dataset keeps of the flight order
  double gps_noise_horizontal = 1.5, gps_noise_vertical = 3.0;  // metres (1 sigma)
  // Error of the recorded heading (yaw), degrees (1 sigma): a drone's compass and IMU are within
  // a few degrees.
  double heading_noise_deg = 3.0;
  void Check() const;
};

struct PlannedView {
  Rigid3d cam_from_world;
  double timestamp = 0;
};

// World-to-camera pose of a camera at `center` looking along `forward`; the image's up edge
// points towards `up_hint` (projected), as a gimbal holds it.
Rigid3d LookAlong(const Eigen::Vector3d& center, const Eigen::Vector3d& forward,
                  const Eigen::Vector3d& up_hint);

// The views of one flight for a camera (its field of view sets the strip spacing).
std::vector<PlannedView> PlanFlight(const FlightSpec& spec, const Camera& camera);

}  // namespace g3ar
