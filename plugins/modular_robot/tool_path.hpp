// Tool paths of the modular robot: straight Cartesian lines under a trapezoidal time law, the
// dome-shaped top of a cylinder as a milling spiral, a CSV file of poses, and the resampling of
// a polyline of poses at a feed, ramped up from rest and down to it. Poses are tool poses in
// whatever frame the caller gives them (the plugin uses the cell's); nothing here knows about
// robots.
#pragma once

#include <cellvisor/kinematics/pose.hpp>
#include <filesystem>
#include <string>
#include <vector>

namespace cellvisor::modular_robot {

namespace kin = cellvisor::kinematics;

// Samples every `period` seconds of a straight line from `from` to `to` (position lerp,
// orientation slerp), trapezoidal in the path parameter; the slower of the linear and angular
// laws sets the time. The first sample is `from`, the last exactly `to`.
std::vector<kin::Pose> line_samples(const kin::Pose& from, const kin::Pose& to, double speed_m_s,
                                    double acceleration_m_s2, double angular_speed_rad_s,
                                    double angular_acceleration_rad_s2, double period);

// The dome-shaped top of a cylinder: a spherical cap of base radius `radius` and height
// `height` on the cylinder's top face, milled by a spiral from the rim to the apex with
// `stepover` between turns. In the frame of the top face's centre with z pointing into the
// material (the tool's approach direction), so the cap rises towards -z. `stock` is the
// material left on the surface (the rough pass leaves some, the finish pass none): the tool
// tip runs that far off the surface along the cap's normal. Waypoints at most `spacing` apart.
struct DomeSpec {
  double radius = 0.075;
  double height = 0.02;
  double stepover = 0.005;
  double stock = 0.0;
  double spacing = 0.002;
};
std::vector<kin::Pose> dome_path(const DomeSpec& dome);

// Rows `x, y, z[, roll, pitch, yaw]` (m, rad); blank lines, lines starting with '#' and a
// first line that is not numbers (a header) are skipped. Throws std::runtime_error naming the
// file and line.
std::vector<kin::Pose> read_pose_csv(const std::filesystem::path& file);

// The polyline through `waypoints` sampled every `period` seconds under a trapezoidal law in
// its length: from rest up to `feed_m_s` at `acceleration_m_s2`, on at the feed, and down to
// rest at the last waypoint (included exactly); positions interpolated linearly, orientations
// by slerp.
std::vector<kin::Pose> resample(const std::vector<kin::Pose>& waypoints, double feed_m_s,
                                double acceleration_m_s2, double period);

}  // namespace cellvisor::modular_robot
