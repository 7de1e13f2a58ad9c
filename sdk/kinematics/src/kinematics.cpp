#include "cellvisor/kinematics/kinematics.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>

#include "joint_transform.hpp"

namespace cellvisor::kinematics {

using detail::joint_transform;

Pose forward_kinematics(const RobotModel& model, const JointVector& q, LinkFrames& frames) {
  const int n = model.dof();
  frames.clear();
  for (int i = 0; i < n; ++i) {
    const Joint& j = model.joint(i);
    Pose local = joint_transform(model, i, q[i]);
    frames.set(i, j.parent < 0 ? local : frames[j.parent] * local);
  }
  return model.tool_parent() < 0 ? model.tool() : frames[model.tool_parent()] * model.tool();
}

namespace {

// Sines and cosines of theta_i + q_i for the axis-to-axis chain (theta_i alone for a prismatic
// joint), all computed before the chain so their evaluations overlap.
struct ChainAngles {
  std::array<double, kMaxJoints> s, c;
};

void chain_angles(const RobotModel& model, const JointVector& q, ChainAngles& a) {
  const int n = model.dof();
  for (int i = 0; i < n; ++i) {
    const JointKernel& k = model.kernel(i);
    const auto u = static_cast<std::size_t>(i);
    if (!k.revolute) {
      a.s[u] = k.sin_theta, a.c[u] = k.cos_theta;
    } else if (i == 0) {
      detail::sin_cos(q[i], a.s[u], a.c[u]);
    } else {
      detail::sin_cos(k.theta + q[i], a.s[u], a.c[u]);
    }
  }
}

// T <- T Rx(alpha) Tx(a): from frame (i-1)'' onto axis i.
inline void to_axis(Pose& T, const JointKernel& k) {
  Vector3 y = T.R.col(1), z = T.R.col(2);
  T.R.col(1) = k.cos_alpha * y + k.sin_alpha * z;
  T.R.col(2) = k.cos_alpha * z - k.sin_alpha * y;
  T.p += k.a * T.R.col(0);
}

// T <- T Rz(theta + q) Tz(d) (revolute) or T Rz(theta) Tz(d + q) (prismatic): along axis i.
inline void along_axis(Pose& T, const JointKernel& k, double s, double c, double q) {
  detail::z_rotate(T.R, s, c);
  T.p += (k.revolute ? k.dh_d : k.dh_d + q) * T.R.col(2);
}

// T_{0,n''}(q) of a serial chain in the axis-to-axis form; optionally a point and the direction
// of every joint axis on the way.
template <bool kAxes>
Pose axis_chain(const RobotModel& model, const JointVector& q, Vector3* axis = nullptr,
                Vector3* point = nullptr) {
  const int n = model.dof();
  ChainAngles a;
  chain_angles(model, q, a);
  Pose T = model.chain_start();
  if constexpr (kAxes) axis[0] = T.R.col(2), point[0] = T.p;
  if (model.kernel(0).revolute)
    detail::z_rotate(T.R, a.s[0], a.c[0]);
  else
    T.p += q[0] * T.R.col(2);
  for (int i = 1; i < n; ++i) {
    const JointKernel& k = model.kernel(i);
    const auto u = static_cast<std::size_t>(i);
    to_axis(T, k);
    if constexpr (kAxes) axis[u] = T.R.col(2), point[u] = T.p;
    along_axis(T, k, a.s[u], a.c[u], q[i]);
  }
  return T;
}

}  // namespace

Pose forward_kinematics(const RobotModel& model, const JointVector& q) {
  if (model.has_axis_chain()) return axis_chain<false>(model, q) * model.tool_kernel();
  if (model.is_serial()) {
    Pose T;
    for (int i = 0; i < model.dof(); ++i) detail::chain_step(T, model.kernel(i), q[i]);
    return T * model.tool_kernel();
  }
  LinkFrames frames;
  return forward_kinematics(model, q, frames);
}

namespace {

// Columns Ad(T_{0,i}) s_i for the ancestors of `link` (all joints on a serial model).
void fill_space_columns(const RobotModel& model, const LinkFrames& frames, int link, Jacobian& J) {
  const int n = model.dof();
  J.setZero(6, n);
  for (int i = link; i >= 0; i = model.joint(i).parent) {
    const Pose& T = frames[i];
    const Joint& j = model.joint(i);
    Vector3 a = T.R * j.axis;
    if (j.type == JointType::revolute) {
      J.col(i).head<3>() = a;
      J.col(i).tail<3>() = T.p.cross(a);
    } else {
      J.col(i).tail<3>() = a;
    }
  }
}

}  // namespace

Jacobian space_jacobian(const RobotModel& model, const JointVector& q, int link) {
  LinkFrames frames;
  forward_kinematics(model, q, frames);
  Jacobian J;
  fill_space_columns(model, frames, link, J);
  return J;
}

Jacobian space_jacobian(const RobotModel& model, const JointVector& q) {
  return space_jacobian(model, q, model.tool_parent());
}

Jacobian body_jacobian(const RobotModel& model, const JointVector& q) {
  LinkFrames frames;
  Pose tool = forward_kinematics(model, q, frames);
  Jacobian J;
  fill_space_columns(model, frames, model.tool_parent(), J);
  // Ad(T^-1) column by column: w_b = R^T w, v_b = R^T (v - p x w).
  Matrix3 Rt = tool.R.transpose();
  for (int i = 0; i < model.dof(); ++i) {
    Vector3 w = J.col(i).head<3>();
    Vector3 v = J.col(i).tail<3>();
    J.col(i).head<3>() = Rt * w;
    J.col(i).tail<3>() = Rt * (v - tool.p.cross(w));
  }
  return J;
}

Jacobian tool_point_jacobian(const RobotModel& model, const JointVector& q, Pose* tool_pose) {
  if (model.is_serial()) {
    // Along the z-aligned chain the joint axis in base axes is the third column.
    const int n = model.dof();
    std::array<Vector3, kMaxJoints> axis, origin;
    Pose T;
    if (model.has_axis_chain()) {
      T = axis_chain<true>(model, q, axis.data(), origin.data());
    } else {
      for (int i = 0; i < n; ++i) {
        T = T * model.kernel(i).C;
        axis[static_cast<std::size_t>(i)] = T.R.col(2);
        origin[static_cast<std::size_t>(i)] = T.p;
        detail::z_motion(T, model.kernel(i), q[i]);
      }
    }
    T = T * model.tool_kernel();
    if (tool_pose) *tool_pose = T;
    Jacobian J(6, n);
    for (int i = 0; i < n; ++i) {
      const Vector3& a = axis[static_cast<std::size_t>(i)];
      if (model.kernel(i).revolute) {
        J.col(i).head<3>() = a;
        J.col(i).tail<3>() = a.cross(T.p - origin[static_cast<std::size_t>(i)]);
      } else {
        J.col(i).head<3>().setZero();
        J.col(i).tail<3>() = a;
      }
    }
    return J;
  }
  LinkFrames frames;
  Pose tool = forward_kinematics(model, q, frames);
  if (tool_pose) *tool_pose = tool;
  const int n = model.dof();
  Jacobian J;
  J.setZero(6, n);
  for (int i = model.tool_parent(); i >= 0; i = model.joint(i).parent) {
    const Pose& T = frames[i];
    const Joint& j = model.joint(i);
    Vector3 a = T.R * j.axis;
    if (j.type == JointType::revolute) {
      J.col(i).head<3>() = a;
      J.col(i).tail<3>() = a.cross(tool.p - T.p);
    } else {
      J.col(i).tail<3>() = a;
    }
  }
  return J;
}

double manipulability(const RobotModel& model, const JointVector& q) {
  Jacobian J = tool_point_jacobian(model, q);
  // A robot with fewer than six joints has a rank-deficient J J^T everywhere; use J^T J there.
  double d = model.dof() >= 6 ? Matrix6(J * J.transpose()).determinant()
                              : JointMatrix(J.transpose() * J).determinant();
  return d > 0 ? std::sqrt(d) : 0.0;
}

}  // namespace cellvisor::kinematics
