#include "cellvisor/kinematics/pose.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace cellvisor::kinematics {

Vector6 Twist::vector() const {
  Vector6 v;
  v << angular, linear;
  return v;
}

Twist Twist::from_vector(const Vector6& v) { return {v.head<3>(), v.tail<3>()}; }

Vector6 Wrench::vector() const {
  Vector6 v;
  v << torque, force;
  return v;
}

Matrix3 skew(const Vector3& w) {
  Matrix3 m;
  m << 0, -w.z(), w.y(), w.z(), 0, -w.x(), -w.y(), w.x(), 0;
  return m;
}

Matrix3 rotation_rpy(const Vector3& rpy) {
  return (Eigen::AngleAxisd(rpy.z(), Vector3::UnitZ()) * Eigen::AngleAxisd(rpy.y(), Vector3::UnitY()) *
          Eigen::AngleAxisd(rpy.x(), Vector3::UnitX()))
      .toRotationMatrix();
}

Vector3 rpy_from_rotation(const Matrix3& R) {
  double pitch = std::atan2(-R(2, 0), std::hypot(R(0, 0), R(1, 0)));
  if (std::hypot(R(0, 0), R(1, 0)) < 1e-12) {
    // Gimbal lock: only yaw - roll (or yaw + roll) is defined; put it all in yaw.
    double yaw = pitch > 0 ? std::atan2(-R(0, 1), R(1, 1)) : std::atan2(-R(0, 1), R(1, 1));
    return {0.0, pitch, yaw};
  }
  return {std::atan2(R(2, 1), R(2, 2)), pitch, std::atan2(R(1, 0), R(0, 0))};
}

Pose Pose::from_xyz_rpy(const Vector3& xyz, const Vector3& rpy) { return {rotation_rpy(rpy), xyz}; }

Pose Pose::from_matrix(const Eigen::Matrix4d& m) { return {m.topLeftCorner<3, 3>(), m.topRightCorner<3, 1>()}; }

Eigen::Matrix4d Pose::matrix() const {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = R;
  m.topRightCorner<3, 1>() = p;
  return m;
}

Vector3 Pose::rpy() const { return rpy_from_rotation(R); }

Matrix6 Pose::adjoint() const {
  Matrix6 a = Matrix6::Zero();
  a.topLeftCorner<3, 3>() = R;
  a.bottomRightCorner<3, 3>() = R;
  a.bottomLeftCorner<3, 3>() = skew(p) * R;
  return a;
}

Matrix3 rotation_about(const Vector3& a, double angle) {
  double s = std::sin(angle), c = std::cos(angle), v = 1.0 - c;
  double xs = a.x() * s, ys = a.y() * s, zs = a.z() * s;
  double xv = a.x() * v, yv = a.y() * v, zv = a.z() * v;
  Matrix3 r;
  r << a.x() * xv + c, a.y() * xv - zs, a.z() * xv + ys,  //
      a.x() * yv + zs, a.y() * yv + c, a.z() * yv - xs,    //
      a.x() * zv - ys, a.y() * zv + xs, a.z() * zv + c;
  return r;
}

Matrix3 exp_so3(const Vector3& w) {
  double theta = w.norm();
  if (theta < 1e-14) return Matrix3::Identity() + skew(w);
  return rotation_about(w / theta, theta);
}

Vector3 log_so3(const Matrix3& R) {
  double c = std::clamp((R.trace() - 1.0) * 0.5, -1.0, 1.0);
  Vector3 vee(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));
  double s = 0.5 * vee.norm();
  double theta = std::atan2(s, c);
  if (theta < 1e-6) {
    // theta / (2 sin theta) ~ 1/2 (1 + theta^2 / 6)
    return 0.5 * (1.0 + theta * theta / 6.0) * vee;
  }
  if (theta < std::numbers::pi - 1e-6) return theta / (2.0 * s) * vee;
  // Near pi the antisymmetric part vanishes; read the axis from the symmetric part.
  Matrix3 B = 0.5 * (R + Matrix3::Identity());
  int k = 0;
  B.diagonal().maxCoeff(&k);
  Vector3 axis = B.col(k) / std::sqrt(std::max(B(k, k), 1e-300));
  axis.normalize();
  if (axis.dot(vee) < 0) axis = -axis;
  return theta * axis;
}

Pose exp_se3(const Twist& s, double theta) {
  double wn = s.angular.norm();
  if (wn < 1e-14) return {Matrix3::Identity(), s.linear * theta};
  Vector3 w = s.angular / wn;
  double th = theta * wn;
  Vector3 v = s.linear / wn;
  Matrix3 R = rotation_about(w, th);
  Matrix3 W = skew(w);
  Vector3 p = (Matrix3::Identity() * th + (1.0 - std::cos(th)) * W + (th - std::sin(th)) * W * W) * v;
  return {R, p};
}

Pose exp_se3(const Vector6& xi) { return exp_se3(Twist::from_vector(xi), 1.0); }

RevoluteScrew::RevoluteScrew(const Vector3& w, const Vector3& r)
    : K(skew(w)), K2(K * K), Kr(K * r), K2r(K2 * r) {}

Pose RevoluteScrew::exp(double s, double c) const {
  const double v = 1.0 - c;
  return {Matrix3::Identity() + s * K + v * K2, -(s * Kr + v * K2r)};
}

Vector6 log_se3(const Pose& T) {
  Vector3 w = log_so3(T.R);
  double th = w.norm();
  Vector6 xi;
  if (th < 1e-10) {
    xi << w, T.p - 0.5 * w.cross(T.p);
    return xi;
  }
  Matrix3 W = skew(w / th);
  double half = 0.5 * th;
  // G^-1(th) = I/th - W/2 + (1/th - cot(th/2)/2) W^2, applied to p, times th.
  Matrix3 Ginv = Matrix3::Identity() / th - 0.5 * W + (1.0 / th - 0.5 / std::tan(half)) * W * W;
  xi << w, th * (Ginv * T.p);
  return xi;
}

Matrix3 slerp(const Matrix3& a, const Matrix3& b, double s) {
  return a * exp_so3(s * log_so3(a.transpose() * b));
}

}  // namespace cellvisor::kinematics
