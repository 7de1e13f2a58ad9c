// Rigid-body types of cellvisor kinematics. Conventions, named once:
//  - SI units: metres, radians, kilograms, seconds, newtons.
//  - A Pose `T_ab` maps coordinates in frame b to frame a: x_a = R x_b + p.
//  - Roll-pitch-yaw as in URDF: R = Rz(yaw) * Ry(pitch) * Rx(roll).
//  - A Twist is (angular; linear) = (w; v), a Wrench is (torque; force) = (m; f), both with the
//    reference point at the origin of the frame they are expressed in (Lynch & Park).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace cellvisor::kinematics {

using Vector3 = Eigen::Vector3d;
using Matrix3 = Eigen::Matrix3d;
using Vector6 = Eigen::Matrix<double, 6, 1>;
using Matrix6 = Eigen::Matrix<double, 6, 6>;

// Upper bound on joints per model: joint-space vectors and matrices live on the stack.
inline constexpr int kMaxJoints = 32;
using JointVector = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxJoints, 1>;
using JointMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxJoints, kMaxJoints>;
// Rows (w; v), one column per joint.
using Jacobian = Eigen::Matrix<double, 6, Eigen::Dynamic, 0, 6, kMaxJoints>;

struct Twist {
  Vector3 angular = Vector3::Zero();
  Vector3 linear = Vector3::Zero();
  Vector6 vector() const;
  static Twist from_vector(const Vector6& v);
};

struct Wrench {
  Vector3 torque = Vector3::Zero();
  Vector3 force = Vector3::Zero();
  Vector6 vector() const;
};

struct Pose {
  Matrix3 R = Matrix3::Identity();
  Vector3 p = Vector3::Zero();

  static Pose identity() { return {}; }
  static Pose from_xyz_rpy(const Vector3& xyz, const Vector3& rpy);
  static Pose from_matrix(const Eigen::Matrix4d& m);
  Eigen::Matrix4d matrix() const;
  // Roll, pitch, yaw with pitch in [-pi/2, pi/2]; at gimbal lock roll is 0.
  Vector3 rpy() const;

  Pose operator*(const Pose& b) const { return {R * b.R, R * b.p + p}; }
  Vector3 operator*(const Vector3& x) const { return R * x + p; }
  Pose inverse() const {
    Matrix3 rt = R.transpose();
    return {rt, -(rt * p)};
  }
  // Adjoint map: the twist `t` given in frame b, expressed in frame a (for this = T_ab).
  Twist transform(const Twist& t) const {
    Vector3 w = R * t.angular;
    return {w, p.cross(w) + R * t.linear};
  }
  // Dual adjoint: a wrench given in frame b, expressed in frame a.
  Wrench transform(const Wrench& f) const {
    Vector3 force = R * f.force;
    return {R * f.torque + p.cross(force), force};
  }
  Matrix6 adjoint() const;
};

Matrix3 skew(const Vector3& w);
Matrix3 rotation_rpy(const Vector3& rpy);
Vector3 rpy_from_rotation(const Matrix3& R);
// exp of [w] with w = axis * angle (Rodrigues).
Matrix3 exp_so3(const Vector3& w);
// Rotation vector of R (axis * angle, angle in [0, pi]); robust near 0 and pi.
Vector3 log_so3(const Matrix3& R);
// exp([S] theta) for the unit screw S = (w; v) and a scalar theta.
Pose exp_se3(const Twist& screw, double theta);
// exp of a twist as a 6-vector (w; v).
Pose exp_se3(const Vector6& xi);

// exp([S] t) of one revolute screw (unit axis w through the point r) for many angles, by terms
// made once (Rodrigues' formula: R = I + sin t K + (1 - cos t) K^2 with K = [w]x, and the
// translation (I - R) r that keeps the axis in place). Given sin t and cos t, as a solver that
// found the angle from them has them, it takes no trigonometry.
struct RevoluteScrew {
  RevoluteScrew() = default;
  RevoluteScrew(const Vector3& w, const Vector3& r);
  Pose exp(double sin_t, double cos_t) const;

  Matrix3 K = Matrix3::Zero(), K2 = Matrix3::Zero();
  Vector3 Kr = Vector3::Zero(), K2r = Vector3::Zero();
};
// The twist xi with exp(xi) = T.
Vector6 log_se3(const Pose& T);
// Rotation about a unit axis by angle, faster than exp_so3 when the axis is known to be unit.
Matrix3 rotation_about(const Vector3& unit_axis, double angle);
// Spherical linear interpolation between two rotations, s in [0, 1].
Matrix3 slerp(const Matrix3& a, const Matrix3& b, double s);

}  // namespace cellvisor::kinematics
