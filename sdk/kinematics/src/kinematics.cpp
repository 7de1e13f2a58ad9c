#include "cellvisor/kinematics/kinematics.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>

#include "joint_transform.hpp"

namespace cellvisor::kinematics {

using detail::joint_transform;

Pose forward_kinematics(const RobotModel& model, const JointVector& q, LinkFrames& frames) {
  const int n = model.dof();
  frames.count = n;
  for (int i = 0; i < n; ++i) {
    const Joint& j = model.joint(i);
    Pose local = joint_transform(model, i, q[i]);
    frames.link[static_cast<std::size_t>(i)] = j.parent < 0 ? local : frames[j.parent] * local;
  }
  return model.tool_parent() < 0 ? model.tool() : frames[model.tool_parent()] * model.tool();
}

Pose forward_kinematics(const RobotModel& model, const JointVector& q) {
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
    for (int i = 0; i < n; ++i) {
      T = T * model.kernel(i).C;
      axis[static_cast<std::size_t>(i)] = T.R.col(2);
      origin[static_cast<std::size_t>(i)] = T.p;
      detail::z_motion(T, model.kernel(i), q[i]);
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
  double d = model.dof() >= 6 ? Matrix6(J * J.transpose()).determinant() : JointMatrix(J.transpose() * J).determinant();
  return d > 0 ? std::sqrt(d) : 0.0;
}

}  // namespace cellvisor::kinematics
