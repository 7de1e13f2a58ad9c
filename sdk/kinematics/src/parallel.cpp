// Closed-chain model generation: catalog + AIM with "parallel": true -> one serial Local POE
// chain per leg, ending in the platform frame, and the mobility check.
#include "cellvisor/kinematics/parallel.hpp"

#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <functional>
#include <numbers>

#include "cellvisor/kinematics/error.hpp"
#include "cellvisor/kinematics/ik.hpp"
#include "cellvisor/kinematics/kinematics.hpp"
#include "inertia.hpp"

namespace cellvisor::kinematics {

namespace {

const Pose kFlip{rotation_about(Vector3::UnitX(), std::numbers::pi), Vector3::Zero()};

// Frame of the module on the far side of `c`, given the frame of the module on the near side.
Pose across(const AssemblyIncidenceMatrix& a, const Connection& c, int near, const Pose& W_near) {
  const auto& insts = a.instances();
  const Pose& Pf =
      insts[static_cast<std::size_t>(c.from.instance)].spec->find_port(c.from.port)->frame;
  const Pose& Pt = insts[static_cast<std::size_t>(c.to.instance)].spec->find_port(c.to.port)->frame;
  Pose mate = Pose{rotation_about(Vector3::UnitZ(), c.angle), Vector3::Zero()} * kFlip;
  if (near == c.from.instance) return W_near * Pf * mate * Pt.inverse();
  return W_near * Pt * mate.inverse() * Pf.inverse();
}

// The joints crossed inside a module from body `from` to body `to`, with the sense of each
// (+1 when crossed from its parent body to its child body).
std::vector<std::pair<const JointSpec*, double>> joint_path(const ModuleSpec& m,
                                                            const std::string& from,
                                                            const std::string& to) {
  std::vector<std::pair<const JointSpec*, double>> path;
  std::vector<std::string> visited;
  std::function<bool(const std::string&)> dfs = [&](const std::string& body) {
    if (body == to) return true;
    visited.push_back(body);
    for (const auto& j : m.joints) {
      std::string next;
      double sense = 0;
      if (j.parent_body == body) next = j.child_body, sense = 1;
      if (j.child_body == body) next = j.parent_body, sense = -1;
      if (sense == 0 || std::find(visited.begin(), visited.end(), next) != visited.end()) continue;
      path.push_back({&j, sense});
      if (dfs(next)) return true;
      path.pop_back();
    }
    return false;
  };
  dfs(from);
  return path;
}

}  // namespace

ParallelModel ParallelModel::generate(const AssemblyIncidenceMatrix& a) {
  const std::string& src = a.source();
  if (!a.parallel() || a.platform() < 0)
    throw KinematicsError(src, "not a closed-chain assembly (declare \"parallel\": true)");
  const auto& insts = a.instances();
  const auto& conns = a.connections();
  ParallelModel pm;
  pm.name_ = a.name();

  std::vector<Pose> W(insts.size());
  std::vector<bool> placed(insts.size(), false);
  W[static_cast<std::size_t>(a.root())] = a.base();
  placed[static_cast<std::size_t>(a.root())] = true;

  if (a.branches().size() > 6)
    throw KinematicsError(src + "#/connections", "more than six branches to the platform (" +
                                                     std::to_string(a.branches().size()) + ")");
  std::vector<Pose> platform_via;  // platform frame at q = 0 through each leg
  struct PlacedBody {
    int leg, link, instance;  // link: index in the leg's chain, -1 = fixed to the base
    const BodySpec* spec;
    enum class Side { leg, base, platform } side = Side::leg;
  };
  std::vector<PlacedBody> bodies;
  std::vector<std::vector<Joint>> leg_joints;
  std::vector<std::vector<Pose>> joint_frames;
  std::vector<Pose> leg_tools;
  std::vector<Vector3> revolute_axes, prismatic_axes;
  for (const Branch& b : a.branches()) {
    ParallelLeg leg;
    leg.name = b.base_port;
    leg.offset = pm.joint_count_;
    std::vector<Joint> joints;
    std::vector<Pose> X;  // every joint's frame at q = 0, base coordinates
    std::vector<Visual> visuals;
    Pose X_prev;  // base frame
    int near = a.root();
    for (const BranchStep& s : b.steps) {
      auto i = static_cast<std::size_t>(s.instance);
      W[i] = across(a, conns[static_cast<std::size_t>(s.connection)], near,
                    W[static_cast<std::size_t>(near)]);
      placed[i] = true;
      near = s.instance;
      const ModuleSpec& spec = *insts[i].spec;
      const std::string& in_body = spec.find_port(s.in_port)->body;
      const int first = static_cast<int>(joints.size());
      const auto path = joint_path(spec, in_body, spec.find_port(s.out_port)->body);
      // Each body of the module moves with the last joint crossed from the module's input body
      // to it (the joint before the module when none is); a body fixed to the base has no
      // dynamics but is drawn.
      for (const BodySpec& body : spec.bodies) {
        auto crossed = static_cast<int>(
            std::min(joint_path(spec, in_body, body.name).size(), path.size()));
        bodies.push_back({static_cast<int>(pm.legs_.size()), first + crossed - 1,
                          static_cast<int>(i), &body, PlacedBody::Side::leg});
      }
      for (auto [js, sense] : path) {
        Joint j;
        j.name = spec.joints.size() == 1 ? insts[i].name : insts[i].name + "." + js->name;
        j.type = js->type;
        j.parent = static_cast<int>(joints.size()) - 1;
        j.axis = sense * js->axis;
        j.lower = js->lower;
        j.upper = js->upper;
        Pose Xi{W[i].R, W[i] * js->origin};
        j.origin = X_prev.inverse() * Xi;
        X_prev = Xi;
        X.push_back(Xi);
        (j.type == JointType::revolute ? revolute_axes : prismatic_axes).push_back(Xi.R * j.axis);
        joints.push_back(j);
        leg.actuated.push_back(js->actuated);
      }
    }
    if (joints.empty())
      throw KinematicsError(src + "#/connections/" + std::to_string(b.last_connection),
                            "the branch from \"" + b.base_port + "\" has no joint");
    Pose Wp = across(a, conns[static_cast<std::size_t>(b.last_connection)], near,
                     W[static_cast<std::size_t>(near)]);
    platform_via.push_back(Wp);
    if (pm.joint_count_ + static_cast<int>(joints.size()) > kMaxJoints)
      throw KinematicsError(
          src, "more than " + std::to_string(kMaxJoints) + " joints over all branches");
    pm.joint_count_ += static_cast<int>(joints.size());
    leg_joints.push_back(std::move(joints));
    joint_frames.push_back(std::move(X));
    pm.legs_.push_back(std::move(leg));
    leg_tools.push_back(X_prev.inverse() * Wp);
  }
  for (const auto& leg : pm.legs_)
    for (std::size_t j = 0; j < leg.actuated.size(); ++j)
      if (leg.actuated[j]) pm.actuated_.push_back(leg.offset + static_cast<int>(j));

  // The platform and whatever hangs off it (tooling), placed from the first leg.
  auto pi = static_cast<std::size_t>(a.platform());
  W[pi] = platform_via[0];
  placed[pi] = true;
  for (bool progress = true; progress;) {
    progress = false;
    for (const auto& c : conns) {
      auto f = static_cast<std::size_t>(c.from.instance),
           t = static_cast<std::size_t>(c.to.instance);
      if (placed[f] && !placed[t])
        W[t] = across(a, c, c.from.instance, W[f]), placed[t] = progress = true;
      if (placed[t] && !placed[f])
        W[f] = across(a, c, c.to.instance, W[t]), placed[f] = progress = true;
    }
  }
  // The platform and every module reached from it off the legs (spindle, tooling) move with
  // the platform: leg 0's last link carries them.
  {
    std::vector<bool> on_leg(insts.size(), false);
    on_leg[static_cast<std::size_t>(a.root())] = true;
    on_leg[pi] = true;
    for (const Branch& b : a.branches())
      for (const BranchStep& s : b.steps) on_leg[static_cast<std::size_t>(s.instance)] = true;
    // Modules reached from `start` without passing a module of a leg.
    auto reached = [&](int start) {
      std::vector<int> out{start};
      std::vector<bool> seen = on_leg;
      seen[static_cast<std::size_t>(start)] = true;
      for (std::size_t k = 0; k < out.size(); ++k)
        for (const auto& c : conns)
          for (auto [x, y] : {std::pair{c.from.instance, c.to.instance},
                              std::pair{c.to.instance, c.from.instance}})
            if (x == out[k] && !seen[static_cast<std::size_t>(y)])
              seen[static_cast<std::size_t>(y)] = true, out.push_back(y);
      return out;
    };
    const int last = static_cast<int>(leg_joints[0].size()) - 1;
    for (int inst : reached(a.platform()))
      for (const BodySpec& body : insts[static_cast<std::size_t>(inst)].spec->bodies)
        bodies.push_back({0, last, inst, &body, PlacedBody::Side::platform});
    // The base and what is fixed to it: drawn, no dynamics. (A module hanging off a leg's
    // module, on neither side, is not modelled.)
    for (int inst : reached(a.root()))
      for (const BodySpec& body : insts[static_cast<std::size_t>(inst)].spec->bodies)
        bodies.push_back({0, -1, inst, &body, PlacedBody::Side::base});
  }
  std::vector<std::vector<Visual>> leg_visuals(pm.legs_.size());
  for (const PlacedBody& pb : bodies) {
    auto l = static_cast<std::size_t>(pb.leg);
    Pose Xl = pb.link < 0 ? Pose{} : joint_frames[l][static_cast<std::size_t>(pb.link)];
    Pose module_in_link = Xl.inverse() * W[static_cast<std::size_t>(pb.instance)];
    if (pb.link >= 0)
      detail::accumulate(leg_joints[l][static_cast<std::size_t>(pb.link)].link,
                         pb.spec->inertia, module_in_link);
    if (pb.spec->geometry.shape == Geometry::Shape::none) continue;
    // Drawing data: a leg's bodies on the links they move with, the base's in the base frame,
    // the platform's and its tooling's in the platform frame.
    const Pose& Wm = W[static_cast<std::size_t>(pb.instance)];
    switch (pb.side) {
      case PlacedBody::Side::leg: {
        Visual v{pb.link, pb.spec->geometry};
        v.geometry.origin = module_in_link * pb.spec->geometry.origin;
        leg_visuals[l].push_back(v);
        break;
      }
      case PlacedBody::Side::base: {
        Visual v{-1, pb.spec->geometry};
        v.geometry.origin = Wm * pb.spec->geometry.origin;
        pm.base_visuals_.push_back(v);
        break;
      }
      case PlacedBody::Side::platform: {
        Visual v{-1, pb.spec->geometry};
        v.geometry.origin = W[pi].inverse() * Wm * pb.spec->geometry.origin;
        pm.platform_visuals_.push_back(v);
        break;
      }
    }
  }
  for (std::size_t l = 0; l < pm.legs_.size(); ++l) {
    auto& leg = pm.legs_[l];
    leg.chain = RobotModel(a.name() + "/" + leg.name, std::move(leg_joints[l]), leg_tools[l]);
    leg.chain.visuals() = std::move(leg_visuals[l]);
  }

  if (const auto& tm = a.tool()) {
    const auto& inst = insts[static_cast<std::size_t>(tm->at.instance)];
    pm.tool_ = W[pi].inverse() * W[static_cast<std::size_t>(tm->at.instance)] *
               inst.spec->find_port(tm->at.port)->frame * tm->offset;
  }

  // Mobility (Grübler-Kutzbach): n bodies, J one-degree joints, L = J - n + 1 = legs - 1 loops;
  // M = J - lambda L with lambda = 3 when every revolute axis is parallel and every slide is
  // perpendicular to them (a planar mechanism), 6 otherwise.
  Vector3 normal = revolute_axes.empty() ? Vector3::UnitZ() : revolute_axes.front().normalized();
  bool planar = !revolute_axes.empty();
  for (const auto& w : revolute_axes) planar = planar && w.cross(normal).norm() < 1e-9;
  for (const auto& v : prismatic_axes) planar = planar && std::abs(v.dot(normal)) < 1e-9;
  pm.planar_ = planar;
  int lambda = planar ? 3 : 6;
  int loops = static_cast<int>(pm.legs_.size()) - 1;
  int mobility = pm.joint_count_ - lambda * loops;
  std::string formula = "M = J - " + std::to_string(lambda) +
                        " L = " + std::to_string(pm.joint_count_) + " - " + std::to_string(lambda) +
                        " x " + std::to_string(loops) + " = " + std::to_string(mobility) +
                        (planar ? " (planar)" : " (spatial)");
  if (mobility <= 0)
    throw KinematicsError(src + "#/modules",
                          "the platform cannot move: Grübler-Kutzbach gives " + formula);
  if (static_cast<int>(pm.actuated_.size()) != mobility) {
    std::string list;
    for (int k : pm.actuated_) list += (list.empty() ? "" : ", ") + pm.joint_name(k);
    throw KinematicsError(src + "#/modules",
                          std::to_string(pm.actuated_.size()) + " actuated joints (" + list +
                              ") but the platform has " + std::to_string(mobility) +
                              " degrees of freedom (Grübler-Kutzbach: " + formula +
                              "); the actuated joints must equal the mobility");
  }

  // Rows of the loop-closure equations kept by the solvers: per loop, all six (spatial) or
  // the in-plane rotation and the two in-plane translations (planar).
  Matrix3 basis;
  basis.col(2) = normal;
  basis.col(0) = normal.unitOrthogonal();
  basis.col(1) = normal.cross(basis.col(0));
  pm.rows_ = Eigen::MatrixXd::Zero(lambda * loops, 6 * loops);
  for (int l = 0; l < loops; ++l) {
    if (!planar) {
      pm.rows_.block(6 * l, 6 * l, 6, 6).setIdentity();
    } else {
      pm.rows_.block(3 * l, 6 * l, 1, 3) = normal.transpose();
      pm.rows_.block(3 * l + 1, 6 * l + 3, 2, 3) = basis.leftCols(2).transpose();
    }
  }

  double sum = 0;
  for (const auto& leg : pm.legs_) sum += leg.chain.tool().inverse().p.norm();
  pm.length_ = std::max(sum / static_cast<double>(pm.legs_.size()), 1e-3);

  if (!a.home())
    throw KinematicsError(
        src + "#", "a closed-chain assembly declares the \"home\" tool pose it is assembled in");
  pm.home_ = *a.home();
  return pm;
}

ParallelModel ParallelModel::load_file(const std::filesystem::path& path) {
  return generate(AssemblyIncidenceMatrix::load_file(path));
}

ParallelModel ParallelModel::with_leg_chains(std::vector<RobotModel> chains) const {
  if (chains.size() != legs_.size())
    throw KinematicsError(name_, std::to_string(chains.size()) + " leg chains for " +
                                     std::to_string(legs_.size()) + " legs");
  ParallelModel out = *this;
  for (std::size_t l = 0; l < legs_.size(); ++l) {
    if (chains[l].dof() != legs_[l].chain.dof())
      throw KinematicsError(name_, "leg \"" + legs_[l].name + "\" has " +
                                       std::to_string(legs_[l].chain.dof()) + " joints, not " +
                                       std::to_string(chains[l].dof()));
    out.legs_[l].chain = std::move(chains[l]);
  }
  return out;
}

std::string ParallelModel::joint_name(int index) const {
  for (const auto& leg : legs_)
    if (index >= leg.offset && index < leg.offset + leg.chain.dof())
      return leg.name + "/" + leg.chain.joint(index - leg.offset).name;
  return "#" + std::to_string(index);
}

JointVector ParallelModel::actuated(const JointVector& all) const {
  JointVector a(dof());
  for (int k = 0; k < dof(); ++k) a[k] = all[actuated_[static_cast<std::size_t>(k)]];
  return a;
}

JointVector ParallelModel::leg_joints(const JointVector& all, int leg) const {
  const auto& l = legs_[static_cast<std::size_t>(leg)];
  return all.segment(l.offset, l.chain.dof());
}

Pose ParallelModel::tool_pose(const JointVector& all) const {
  return forward_kinematics(legs_[0].chain, leg_joints(all, 0)) * tool_;
}

double ParallelModel::closure_error(const JointVector& all) const {
  Pose T0 = forward_kinematics(legs_[0].chain, leg_joints(all, 0));
  double e = 0;
  for (int k = 1; k < static_cast<int>(legs_.size()); ++k) {
    Pose Tk = forward_kinematics(legs_[static_cast<std::size_t>(k)].chain, leg_joints(all, k));
    e = std::max({e, position_error(Tk, T0), orientation_error(Tk, T0)});
  }
  return e;
}

}  // namespace cellvisor::kinematics
