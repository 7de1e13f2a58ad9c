#include "cellvisor/kinematics/dynamics.hpp"

#include <array>

#include <Eigen/Cholesky>

#include "joint_transform.hpp"

namespace cellvisor::kinematics {

namespace {

using detail::joint_transform;

struct Local {
  std::array<Pose, kMaxJoints> T;  // T_{parent,i}(q)
};

void local_transforms(const RobotModel& model, const JointVector& q, Local& L) {
  for (int i = 0; i < model.dof(); ++i) L.T[static_cast<std::size_t>(i)] = joint_transform(model, i, q[i]);
}

// One Newton-Euler pass. qd == nullptr means zero velocity; `base_acc` is the linear
// acceleration of the base (-gravity for the gravity trick, zero for M).
JointVector rnea(const RobotModel& model, const Local& L, const JointVector* qd, const JointVector& qdd,
                 const Vector3& base_acc, const Wrench* tool_wrench) {
  const int n = model.dof();
  std::array<Vector3, kMaxJoints> w, v, wd, vd, fm, ff;
  for (int i = 0; i < n; ++i) {
    const auto k = static_cast<std::size_t>(i);
    const Joint& j = model.joint(i);
    const Pose& T = L.T[k];
    const int p = j.parent;
    Vector3 wp = Vector3::Zero(), vp = Vector3::Zero(), wdp = Vector3::Zero(), vdp = base_acc;
    if (p >= 0) {
      const auto pk = static_cast<std::size_t>(p);
      wp = w[pk], vp = v[pk], wdp = wd[pk], vdp = vd[pk];
    }
    // Ad_{T^-1}: parent twist seen in frame i.
    Vector3 wi = T.R.transpose() * wp;
    Vector3 vi = T.R.transpose() * (vp + wp.cross(T.p));
    Vector3 wdi = T.R.transpose() * wdp;
    Vector3 vdi = T.R.transpose() * (vdp + wdp.cross(T.p));
    const double qdi = qd ? (*qd)[i] : 0.0;
    if (j.type == JointType::revolute) {
      wi += j.axis * qdi;
      // ad_{V_i} s qd with s = (a; 0): (w x a, v x a) qd
      wdi += wi.cross(j.axis) * qdi + j.axis * qdd[i];
      vdi += vi.cross(j.axis) * qdi;
    } else {
      vi += j.axis * qdi;
      // s = (0; a): (0, w x a) qd
      vdi += wi.cross(j.axis) * qdi + j.axis * qdd[i];
    }
    w[k] = wi, v[k] = vi, wd[k] = wdi, vd[k] = vdi;

    const Inertia& I = j.link;
    const Vector3& c = I.com;
    Vector3 l = I.mass * (vi + wi.cross(c));
    Vector3 h = I.about_com * wi + c.cross(l);
    Vector3 ld = I.mass * (vdi + wdi.cross(c));
    Vector3 hd = I.about_com * wdi + c.cross(ld);
    fm[k] = hd + wi.cross(h) + vi.cross(l);
    ff[k] = ld + wi.cross(l);
  }
  if (tool_wrench && model.tool_parent() >= 0) {
    const auto k = static_cast<std::size_t>(model.tool_parent());
    Wrench e = model.tool().transform(*tool_wrench);
    fm[k] -= e.torque;
    ff[k] -= e.force;
  }
  JointVector tau(n);
  for (int i = n - 1; i >= 0; --i) {
    const auto k = static_cast<std::size_t>(i);
    const Joint& j = model.joint(i);
    tau[i] = j.type == JointType::revolute ? j.axis.dot(fm[k]) : j.axis.dot(ff[k]);
    if (j.parent >= 0) {
      const auto pk = static_cast<std::size_t>(j.parent);
      const Pose& T = L.T[k];
      Vector3 f = T.R * ff[k];
      ff[pk] += f;
      fm[pk] += T.R * fm[k] + T.p.cross(f);
    }
  }
  return tau;
}

}  // namespace

JointVector inverse_dynamics(const RobotModel& model, const JointVector& q, const JointVector& qd,
                             const JointVector& qdd, const Wrench& tool_wrench) {
  Local L;
  local_transforms(model, q, L);
  return rnea(model, L, &qd, qdd, -model.gravity(), &tool_wrench);
}

JointVector gravity_torques(const RobotModel& model, const JointVector& q) {
  Local L;
  local_transforms(model, q, L);
  return rnea(model, L, nullptr, JointVector::Zero(model.dof()), -model.gravity(), nullptr);
}

JointVector coriolis_torques(const RobotModel& model, const JointVector& q, const JointVector& qd) {
  Local L;
  local_transforms(model, q, L);
  return rnea(model, L, &qd, JointVector::Zero(model.dof()), Vector3::Zero(), nullptr);
}

JointMatrix mass_matrix(const RobotModel& model, const JointVector& q) {
  Local L;
  local_transforms(model, q, L);
  const int n = model.dof();
  JointMatrix M(n, n);
  JointVector e = JointVector::Zero(n);
  for (int c = 0; c < n; ++c) {
    e[c] = 1.0;
    M.col(c) = rnea(model, L, nullptr, e, Vector3::Zero(), nullptr);
    e[c] = 0.0;
  }
  // Symmetric in exact arithmetic; make it so to the last bit for the Cholesky users.
  JointMatrix S = 0.5 * (M + M.transpose());
  return S;
}

JointVector forward_dynamics(const RobotModel& model, const JointVector& q, const JointVector& qd,
                             const JointVector& tau, const Wrench& tool_wrench) {
  Local L;
  local_transforms(model, q, L);
  JointVector bias = rnea(model, L, &qd, JointVector::Zero(model.dof()), -model.gravity(), &tool_wrench);
  JointMatrix M = mass_matrix(model, q);
  Eigen::LLT<JointMatrix> llt(M);
  return llt.solve(tau - bias);
}

}  // namespace cellvisor::kinematics
