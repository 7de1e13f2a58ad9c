#include "tool_path.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace cellvisor::modular_robot {

namespace {

// Time to cover `distance` under a trapezoidal law (or a triangular one when it is short).
double trapezoid_time(double distance, double v, double a) {
  if (distance <= 0) return 0;
  if (distance >= v * v / a) return distance / v + v / a;
  return 2 * std::sqrt(distance / a);
}

// Fraction of the way covered at time t of a trapezoid of total time T scaled to [0, 1].
double trapezoid_fraction(double t, double distance, double v, double a) {
  if (distance <= 0) return 1;
  const double ta = std::min(v / a, std::sqrt(distance / a));  // acceleration phase
  const double vp = a * ta;                                    // peak speed
  const double total = trapezoid_time(distance, v, a);
  double s;
  if (t <= ta)
    s = 0.5 * a * t * t;
  else if (t >= total - ta) {
    const double r = std::max(0.0, total - t);
    s = distance - 0.5 * a * r * r;
  } else
    s = 0.5 * a * ta * ta + vp * (t - ta);
  return std::clamp(s / distance, 0.0, 1.0);
}

kin::Pose interpolate(const kin::Pose& a, const kin::Pose& b, double s) {
  kin::Pose p;
  p.p = a.p + s * (b.p - a.p);
  p.R = kin::slerp(a.R, b.R, s);
  return p;
}

}  // namespace

std::vector<kin::Pose> line_samples(const kin::Pose& from, const kin::Pose& to, double speed,
                                    double acceleration, double angular_speed,
                                    double angular_acceleration, double period) {
  const double length = (to.p - from.p).norm();
  const double angle = kin::log_so3(from.R.transpose() * to.R).norm();
  // Both laws scaled to the parameter s in [0, 1]: the slower one sets the pace.
  const double t_lin = trapezoid_time(length, speed, acceleration);
  const double t_ang = trapezoid_time(angle, angular_speed, angular_acceleration);
  std::vector<kin::Pose> out;
  out.push_back(from);
  if (t_lin <= 0 && t_ang <= 0) return out;
  const bool linear = t_lin >= t_ang;
  const double d = linear ? length : angle;
  const double v = linear ? speed : angular_speed;
  const double a = linear ? acceleration : angular_acceleration;
  const double total = std::max(t_lin, t_ang);
  const auto n = static_cast<std::size_t>(std::ceil(total / period - 1e-9));
  for (std::size_t k = 1; k < n; ++k)
    out.push_back(interpolate(from, to, trapezoid_fraction(double(k) * period, d, v, a)));
  out.push_back(to);
  return out;
}

std::vector<kin::Pose> dome_path(const DomeSpec& d) {
  if (!(d.radius > 0) || !(d.height > 0) || !(d.stepover > 0) || !(d.spacing > 0) || d.stock < 0)
    throw std::invalid_argument("the dome needs a positive radius, height, step-over and spacing");
  if (d.height > d.radius)
    throw std::invalid_argument("the dome is at most a half sphere: height <= radius");
  // The cap's sphere: radius rs, centre at depth (rs - h) below the top face, on the axis.
  const double rs = (d.radius * d.radius + d.height * d.height) / (2 * d.height);
  const double turns = d.radius / d.stepover;
  std::vector<kin::Pose> out;
  // Spiral r(phi) = R (1 - phi / (2 pi turns)) from the rim to the apex; the step in phi keeps
  // the waypoints within `spacing` of one another along the rim, where they are farthest apart.
  const double total_phi = 2 * M_PI * turns;
  const double dphi = std::min(0.2, d.spacing / d.radius);
  if (total_phi / dphi > 5e6)
    throw std::invalid_argument(
        "the dome's step-over is too fine for its radius (over 5 million waypoints)");
  const auto n = static_cast<std::size_t>(std::ceil(total_phi / dphi));
  for (std::size_t k = 0; k <= n; ++k) {
    const double phi = total_phi * double(k) / double(n);
    const double r = d.radius * (1 - phi / total_phi);
    // Surface point and outward normal of the cap (in the frame: the cap rises towards -z).
    const double zs = std::sqrt(std::max(0.0, rs * rs - r * r)) - (rs - d.height);
    const kin::Vector3 surface(r * std::cos(phi), r * std::sin(phi), -zs);
    const kin::Vector3 centre(0, 0, rs - d.height);
    const kin::Vector3 normal = (surface - centre).normalized();
    kin::Pose p;
    p.p = surface + d.stock * normal;
    out.push_back(p);
  }
  return out;
}

std::vector<kin::Pose> read_pose_csv(const std::filesystem::path& file) {
  std::ifstream in(file);
  if (!in) throw std::runtime_error(file.string() + ": cannot be read");
  std::vector<kin::Pose> out;
  std::string line;
  int number = 0;
  bool first_row = true;
  while (std::getline(in, line)) {
    ++number;
    const auto first = line.find_first_not_of(" \t\r");
    if (first == std::string::npos || line[first] == '#') continue;
    std::vector<double> v;
    std::stringstream cells(line);
    std::string cell;
    bool numeric = true;
    while (std::getline(cells, cell, ',')) {
      try {
        std::size_t used = 0;
        v.push_back(std::stod(cell, &used));
        if (cell.find_first_not_of(" \t\r", used) != std::string::npos) numeric = false;
      } catch (const std::exception&) {
        numeric = false;
      }
    }
    const bool header = !numeric && first_row;
    first_row = false;
    if (header) continue;
    if (!numeric || (v.size() != 3 && v.size() != 6))
      throw std::runtime_error(file.string() + ":" + std::to_string(number) +
                               ": expected x, y, z[, roll, pitch, yaw] (m, rad)");
    for (double x : v)
      if (!std::isfinite(x))
        throw std::runtime_error(file.string() + ":" + std::to_string(number) +
                                 ": not a finite number");
    const kin::Vector3 rpy = v.size() == 6 ? kin::Vector3(v[3], v[4], v[5]) : kin::Vector3::Zero();
    out.push_back(kin::Pose::from_xyz_rpy(kin::Vector3(v[0], v[1], v[2]), rpy));
  }
  if (out.empty()) throw std::runtime_error(file.string() + ": no poses");
  return out;
}

std::vector<kin::Pose> resample(const std::vector<kin::Pose>& w, double feed, double acceleration,
                                double period) {
  std::vector<kin::Pose> out;
  if (w.empty()) return out;
  out.push_back(w.front());
  std::vector<double> at(w.size(), 0.0);  // length along the polyline at each waypoint
  for (std::size_t i = 1; i < w.size(); ++i) at[i] = at[i - 1] + (w[i].p - w[i - 1].p).norm();
  const double length = at.back();
  const double total = trapezoid_time(length, feed, acceleration);
  std::size_t piece = 1;
  for (std::size_t k = 1; double(k) * period < total; ++k) {
    const double s = length * trapezoid_fraction(double(k) * period, length, feed, acceleration);
    while (piece + 1 < w.size() && at[piece] < s) ++piece;
    const double span = at[piece] - at[piece - 1];
    out.push_back(span > 0 ? interpolate(w[piece - 1], w[piece], (s - at[piece - 1]) / span)
                           : w[piece]);
  }
  if ((out.back().p - w.back().p).norm() > 1e-12 || out.size() == 1) out.push_back(w.back());
  return out;
}

}  // namespace cellvisor::modular_robot
