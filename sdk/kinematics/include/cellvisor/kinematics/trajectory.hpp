// Joint-space and Cartesian trajectories, sampled at a fixed period. Every plan is checked in
// full before it is returned: a refused plan names the first bad sample and the reason, so
// nothing moves on a path that would fail half way.
#pragma once

#include <string>
#include <vector>

#include "cellvisor/kinematics/ik.hpp"
#include "cellvisor/kinematics/model.hpp"

namespace cellvisor::kinematics {

struct TrajectorySample {
  double t = 0.0;
  JointVector q, qd, qdd;
};

struct Trajectory {
  bool ok = false;
  std::vector<TrajectorySample> samples;  // t = 0, period, 2 period, ..., duration (last exact)
  double duration = 0.0;
  int failed_sample = -1;  // when refused
  std::string reason;      // when refused
};

enum class Profile { trapezoidal, quintic };

struct JointLimits {
  JointVector max_velocity;      // per joint, > 0
  JointVector max_acceleration;  // per joint, > 0
};

// Straight line in joint space; all joints start and arrive together, each within its velocity
// and acceleration limit (the slowest joint sets the common time law).
Trajectory plan_joint_move(const RobotModel& model, const JointVector& from, const JointVector& to,
                           const JointLimits& limits, Profile profile, double period);

struct CartesianLimits {
  double max_speed = 0.25;                 // m/s of the tool origin
  double max_acceleration = 1.0;           // m/s^2
  double max_angular_speed = 1.0;          // rad/s
  double max_angular_acceleration = 4.0;   // rad/s^2
  double min_manipulability = 1e-3;        // refuse samples closer to a singularity
  JointVector max_joint_velocity;          // optional (empty = not checked)
};

// Straight line of the tool origin with slerp of the orientation, a trapezoidal time law; IK
// per sample seeded from the previous sample.
Trajectory plan_cartesian_line(const RobotModel& model, const JointVector& from, const Pose& to,
                               const CartesianLimits& limits, double period);

}  // namespace cellvisor::kinematics
