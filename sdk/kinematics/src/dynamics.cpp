#include "cellvisor/kinematics/dynamics.hpp"

#include <Eigen/Cholesky>
#include <array>

#include "joint_transform.hpp"

namespace cellvisor::kinematics {

namespace {

// T_{parent',i'}(q) = C_i Z(q_i) of every joint, in the z-aligned joint frames (model.hpp), where
// the joint axis is z: its twist is a unit vector of the basis and every product with it is a
// pick of components. Only the model's joints are written.
struct Links {
  std::array<Matrix3, kMaxJoints> R;
  std::array<Vector3, kMaxJoints> p;
};

void link_transforms(const RobotModel& model, const JointVector& q, Links& L) {
  const int n = model.dof();
  for (int i = 0; i < n; ++i) {
    const JointKernel& k = model.kernel(i);
    const auto u = static_cast<std::size_t>(i);
    L.R[u] = k.C.R;
    if (k.revolute) {
      double s, c;
      detail::sin_cos(q[i], s, c);
      detail::z_rotate(L.R[u], s, c);
      L.p[u] = k.C.p;
    } else {
      L.p[u] = k.C.p + k.C.R.col(2) * q[i];
    }
  }
}

// One Newton-Euler pass. qd == nullptr and qdd == nullptr mean zero; `base_acc` is the linear
// acceleration of the base (-gravity for the gravity trick, zero for the Coriolis terms).
JointVector rnea(const RobotModel& model, const Links& L, const JointVector* qd,
                 const JointVector* qdd, const Vector3& base_acc, const Wrench* tool_wrench) {
  const int n = model.dof();
  std::array<Vector3, kMaxJoints> w, v, wd, vd, fm, ff;
  for (int i = 0; i < n; ++i) {
    const auto k = static_cast<std::size_t>(i);
    const JointKernel& K = model.kernel(i);
    const Matrix3& R = L.R[k];
    const Vector3& P = L.p[k];
    const int p = model.joint(i).parent;
    Vector3 wi, vi, wdi, vdi;
    if (p >= 0) {
      // Ad_{T^-1}: the parent's twist and its rate seen in frame i.
      const auto pk = static_cast<std::size_t>(p);
      wi.noalias() = R.transpose() * w[pk];
      vi.noalias() = R.transpose() * (v[pk] + w[pk].cross(P));
      wdi.noalias() = R.transpose() * wd[pk];
      vdi.noalias() = R.transpose() * (vd[pk] + wd[pk].cross(P));
    } else {
      wi.setZero();
      vi.setZero();
      wdi.setZero();
      vdi.noalias() = R.transpose() * base_acc;
    }
    const double qdi = qd ? (*qd)[i] : 0.0, qddi = qdd ? (*qdd)[i] : 0.0;
    if (K.revolute) {
      // s = (z; 0): V += s qd, Vd += ad_V s qd + s qdd = (w x z, v x z) qd + s qdd.
      wi.z() += qdi;
      wdi.x() += wi.y() * qdi;
      wdi.y() -= wi.x() * qdi;
      wdi.z() += qddi;
      vdi.x() += vi.y() * qdi;
      vdi.y() -= vi.x() * qdi;
    } else {
      // s = (0; z): (0, w x z) qd + s qdd.
      vi.z() += qdi;
      vdi.x() += wi.y() * qdi;
      vdi.y() -= wi.x() * qdi;
      vdi.z() += qddi;
    }
    w[k] = wi, v[k] = vi, wd[k] = wdi, vd[k] = vdi;

    const Vector3& c = K.com;
    const Vector3 l = K.mass * (vi + wi.cross(c));
    const Vector3 h = K.inertia * wi + c.cross(l);
    const Vector3 ld = K.mass * (vdi + wdi.cross(c));
    const Vector3 hd = K.inertia * wdi + c.cross(ld);
    fm[k] = hd + wi.cross(h) + vi.cross(l);
    ff[k] = ld + wi.cross(l);
  }
  if (tool_wrench && model.tool_parent() >= 0) {
    const auto k = static_cast<std::size_t>(model.tool_parent());
    const Wrench e = model.tool_kernel().transform(*tool_wrench);
    fm[k] -= e.torque;
    ff[k] -= e.force;
  }
  JointVector tau(n);
  for (int i = n - 1; i >= 0; --i) {
    const auto k = static_cast<std::size_t>(i);
    tau[i] = model.kernel(i).revolute ? fm[k].z() : ff[k].z();
    const int p = model.joint(i).parent;
    if (p >= 0) {
      const auto pk = static_cast<std::size_t>(p);
      const Vector3 f = L.R[k] * ff[k];
      ff[pk] += f;
      fm[pk] += L.R[k] * fm[k] + L.p[k].cross(f);
    }
  }
  return tau;
}

// The composite-rigid-body algorithm: the inertia of each subtree gathered in its root's frame,
// then M_ij = s_j^T (X_ji^* I_i^c s_i) up the ancestors. Rows (w; v): the twist of a z-aligned
// joint is column 2 (revolute) or 5 (prismatic) of the basis.
JointMatrix crba(const RobotModel& model, const Links& L) {
  const int n = model.dof();
  std::array<Matrix6, kMaxJoints> Ic;
  for (int i = 0; i < n; ++i) Ic[static_cast<std::size_t>(i)] = model.kernel(i).spatial_inertia;
  for (int i = n - 1; i >= 0; --i) {
    const int p = model.joint(i).parent;
    if (p < 0) continue;
    const auto k = static_cast<std::size_t>(i);
    // Twists of the parent frame seen in frame i: X = Ad(T_{p,i}^-1).
    const Matrix3 Rt = L.R[k].transpose();
    Matrix6 X;
    X.topLeftCorner<3, 3>() = Rt;
    X.topRightCorner<3, 3>().setZero();
    X.bottomLeftCorner<3, 3>().noalias() = -Rt * skew(L.p[k]);
    X.bottomRightCorner<3, 3>() = Rt;
    Ic[static_cast<std::size_t>(p)].noalias() += X.transpose() * (Ic[k] * X);
  }
  JointMatrix M = JointMatrix::Zero(n, n);  // joints on different branches stay zero
  for (int i = 0; i < n; ++i) {
    const auto k = static_cast<std::size_t>(i);
    Vector6 F = Ic[k].col(model.kernel(i).revolute ? 2 : 5);
    M(i, i) = F[model.kernel(i).revolute ? 2 : 5];
    for (int j = i; model.joint(j).parent >= 0;) {
      // The wrench carried into the parent's frame: (R m + p x R f; R f).
      const auto u = static_cast<std::size_t>(j);
      const Vector3 f = L.R[u] * F.tail<3>();
      const Vector3 m = L.R[u] * F.head<3>() + L.p[u].cross(f);
      F << m, f;
      j = model.joint(j).parent;
      M(i, j) = M(j, i) = F[model.kernel(j).revolute ? 2 : 5];
    }
  }
  return M;
}

}  // namespace

JointVector inverse_dynamics(const RobotModel& model, const JointVector& q, const JointVector& qd,
                             const JointVector& qdd, const Wrench& tool_wrench) {
  // The rates are read only after the link transforms: fetched now, a caller going through a
  // long trajectory does not wait for them twice.
  const int last = model.dof() - 1;
  for (const JointVector* v : {&q, &qd, &qdd}) {
    __builtin_prefetch(v->data());
    __builtin_prefetch(v->data() + last);
  }
  Links L;
  link_transforms(model, q, L);
  return rnea(model, L, &qd, &qdd, -model.gravity(), &tool_wrench);
}

JointVector gravity_torques(const RobotModel& model, const JointVector& q) {
  Links L;
  link_transforms(model, q, L);
  return rnea(model, L, nullptr, nullptr, -model.gravity(), nullptr);
}

JointVector coriolis_torques(const RobotModel& model, const JointVector& q, const JointVector& qd) {
  Links L;
  link_transforms(model, q, L);
  return rnea(model, L, &qd, nullptr, Vector3::Zero(), nullptr);
}

JointMatrix mass_matrix(const RobotModel& model, const JointVector& q) {
  Links L;
  link_transforms(model, q, L);
  return crba(model, L);
}

JointVector forward_dynamics(const RobotModel& model, const JointVector& q, const JointVector& qd,
                             const JointVector& tau, const Wrench& tool_wrench) {
  // One set of link transforms for both the bias torques and the mass matrix.
  Links L;
  link_transforms(model, q, L);
  const JointVector bias = rnea(model, L, &qd, nullptr, -model.gravity(), &tool_wrench);
  const JointMatrix M = crba(model, L);
  Eigen::LLT<JointMatrix> llt(M);
  return llt.solve(tau - bias);
}

}  // namespace cellvisor::kinematics
