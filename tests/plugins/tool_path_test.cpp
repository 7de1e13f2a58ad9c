// The modular robot's tool paths (plugins/modular_robot/tool_path.cpp, compiled in): a polyline
// resampled at a feed starts from rest, never exceeds the feed or the acceleration, stays on the
// polyline and ends exactly at its last waypoint, at rest.
#include "modular_robot/tool_path.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

using namespace cellvisor::modular_robot;

namespace {

kin::Pose at(double x, double y, double z) {
  kin::Pose p;
  p.p = kin::Vector3(x, y, z);
  return p;
}

// Distance from p to the polyline through w.
double off_polyline(const kin::Vector3& p, const std::vector<kin::Pose>& w) {
  double best = 1e300;
  for (std::size_t i = 1; i < w.size(); ++i) {
    const kin::Vector3 a = w[i - 1].p, d = w[i].p - a;
    const double s = std::clamp((p - a).dot(d) / d.squaredNorm(), 0.0, 1.0);
    best = std::min(best, (a + s * d - p).norm());
  }
  return best;
}

struct Profile {
  std::vector<double> speed;  // per step, m/s
  double max_speed = 0, max_speed_change = 0;
};

Profile profile(const std::vector<kin::Pose>& s, double period) {
  Profile p;
  for (std::size_t k = 1; k < s.size(); ++k) {
    p.speed.push_back((s[k].p - s[k - 1].p).norm() / period);
    p.max_speed = std::max(p.max_speed, p.speed.back());
    if (k > 1)
      p.max_speed_change = std::max(p.max_speed_change, std::abs(p.speed[k - 1] - p.speed[k - 2]));
  }
  return p;
}

}  // namespace

TEST(Resample, RampsUpFromRestToTheFeedAndDownToRestAtTheEnd) {
  const double feed = 0.05, accel = 0.5, period = 0.004;
  const std::vector<kin::Pose> w{at(0, 0, 0), at(0.04, 0, 0), at(0.1, 0, 0)};
  const auto s = resample(w, feed, accel, period);
  ASSERT_GT(s.size(), 10u);
  EXPECT_EQ((s.front().p - w.front().p).norm(), 0.0);
  EXPECT_EQ((s.back().p - w.back().p).norm(), 0.0);
  const Profile p = profile(s, period);
  // From rest: the first step is the half-period's worth of a * t (0.5 a dt).
  EXPECT_NEAR(p.speed.front(), 0.5 * accel * period, 1e-9);
  EXPECT_LE(p.speed.back(), accel * period * (1 + 1e-6));  // and back down to rest
  EXPECT_LE(p.max_speed, feed * (1 + 1e-9));
  EXPECT_GE(p.max_speed, feed * (1 - 1e-9));                  // it does reach the feed
  EXPECT_LE(p.max_speed_change, accel * period * (1 + 1e-6));  // and never jumps to it
  // The time is the trapezoid's: length / feed + feed / acceleration.
  const double total = 0.1 / feed + feed / accel;
  EXPECT_NEAR(double(s.size() - 1) * period, total, period);
  for (const auto& x : s) EXPECT_LT(x.p.tail<2>().norm(), 1e-15);
}

TEST(Resample, AShortPathPeaksBelowTheFeed) {
  const double feed = 0.05, accel = 0.5, period = 0.001;
  const std::vector<kin::Pose> w{at(0, 0, 0), at(0.001, 0, 0)};  // shorter than feed^2 / a
  const auto s = resample(w, feed, accel, period);
  const Profile p = profile(s, period);
  EXPECT_LE(p.max_speed, std::sqrt(accel * 0.001) * 1.01);  // the triangle's peak
  EXPECT_LT(p.max_speed, feed / 2);
  EXPECT_NEAR(double(s.size() - 1) * period, 2 * std::sqrt(0.001 / accel), period);
  EXPECT_EQ((s.back().p - w.back().p).norm(), 0.0);
}

TEST(Resample, CornersAndRepeatedWaypointsStayOnThePolyline) {
  const double feed = 0.04, accel = 0.5, period = 0.01;
  const std::vector<kin::Pose> w{at(0.02, 0.02, 0),   at(-0.02, 0.02, 0), at(-0.02, 0.02, 0),
                                 at(-0.02, -0.02, 0), at(0.02, -0.02, 0), at(0.02, 0.02, 0)};
  const auto s = resample(w, feed, accel, period);
  double covered = 0;
  for (std::size_t k = 0; k < s.size(); ++k) {
    EXPECT_LT(off_polyline(s[k].p, w), 1e-12) << k;
    if (k) covered += (s[k].p - s[k - 1].p).norm();
  }
  // Chords cut the corners: the samples cover at most the 160 mm and nearly all of it.
  EXPECT_LE(covered, 0.16 + 1e-12);
  EXPECT_GT(covered, 0.16 - 4 * feed * period);
  const Profile p = profile(s, period);
  EXPECT_LE(p.max_speed, feed * (1 + 1e-9));
  EXPECT_NEAR(p.speed.front(), 0.5 * accel * period, 1e-9);
  EXPECT_EQ((s.back().p - w.back().p).norm(), 0.0);
}
