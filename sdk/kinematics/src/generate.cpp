// Model generation: catalog + Assembly Incidence Matrix -> Local POE model.
#include <cmath>
#include <functional>
#include <numbers>

#include "cellvisor/kinematics/assembly.hpp"
#include "cellvisor/kinematics/error.hpp"
#include "cellvisor/kinematics/model.hpp"
#include "inertia.hpp"

namespace cellvisor::kinematics {

namespace {

Pose rot_z(double a) { return {rotation_about(Vector3::UnitZ(), a), Vector3::Zero()}; }
const Pose kFlip{rotation_about(Vector3::UnitX(), std::numbers::pi), Vector3::Zero()};

struct BodyNode {
  int instance;
  int body;
};

struct Edge {
  int a, b;                      // global body ids; for a joint a = parent side in the module
  const JointSpec* joint;        // nullptr = rigid
  int instance;
};

}  // namespace

RobotModel generate_model(const AssemblyIncidenceMatrix& a) {
  const std::string& src = a.source();
  const auto& insts = a.instances();
  if (a.parallel() && a.connections().size() >= insts.size())
    throw KinematicsError(src, "closed-chain (parallel) assembly: model generation covers serial and tree-shaped robots");

  // Zero-configuration pose of every module frame, walking the connections from the root.
  std::vector<Pose> W(insts.size());
  std::vector<bool> placed(insts.size(), false);
  W[static_cast<std::size_t>(a.root())] = a.base();
  placed[static_cast<std::size_t>(a.root())] = true;
  for (bool progress = true; progress;) {
    progress = false;
    for (const auto& c : a.connections()) {
      auto fi = static_cast<std::size_t>(c.from.instance), ti = static_cast<std::size_t>(c.to.instance);
      const Pose& Pf = insts[fi].spec->find_port(c.from.port)->frame;
      const Pose& Pt = insts[ti].spec->find_port(c.to.port)->frame;
      Pose mate = rot_z(c.angle) * kFlip;
      if (placed[fi] && !placed[ti]) {
        W[ti] = W[fi] * Pf * mate * Pt.inverse();
        placed[ti] = progress = true;
      } else if (placed[ti] && !placed[fi]) {
        W[fi] = W[ti] * Pt * mate.inverse() * Pf.inverse();
        placed[fi] = progress = true;
      }
    }
  }

  // The body graph: module-internal joints and rigid joins (ports, and drives locked by couplings).
  std::vector<BodyNode> bodies;
  std::vector<int> first_body(insts.size());
  for (std::size_t i = 0; i < insts.size(); ++i) {
    first_body[i] = static_cast<int>(bodies.size());
    for (std::size_t b = 0; b < insts[i].spec->bodies.size(); ++b) bodies.push_back({static_cast<int>(i), static_cast<int>(b)});
  }
  auto body_id = [&](int inst, const std::string& body) {
    return first_body[static_cast<std::size_t>(inst)] + insts[static_cast<std::size_t>(inst)].spec->body_index(body);
  };
  auto coupled_as = [&](int inst, const std::string& joint, bool driver) -> const Coupling* {
    for (const auto& c : a.couplings())
      if ((driver ? c.driver_instance : c.driven_instance) == inst && (driver ? c.driver_joint : c.driven_joint) == joint) return &c;
    return nullptr;
  };
  std::vector<std::vector<Edge>> adj(bodies.size());
  auto add_edge = [&](const Edge& e) {
    adj[static_cast<std::size_t>(e.a)].push_back(e);
    adj[static_cast<std::size_t>(e.b)].push_back(e);
  };
  for (std::size_t i = 0; i < insts.size(); ++i) {
    int inst = static_cast<int>(i);
    for (const auto& j : insts[i].spec->joints) {
      bool locked = coupled_as(inst, j.name, true) != nullptr;
      if (!j.actuated && !coupled_as(inst, j.name, false))
        throw KinematicsError(src + ": module instance \"" + insts[i].name + "\"",
                              "passive joint \"" + j.name + "\" in an open chain has no driver; declare a coupling");
      add_edge({body_id(inst, j.parent_body), body_id(inst, j.child_body), locked ? nullptr : &j, inst});
    }
  }
  for (const auto& c : a.connections()) {
    const auto& fs = *insts[static_cast<std::size_t>(c.from.instance)].spec;
    const auto& ts = *insts[static_cast<std::size_t>(c.to.instance)].spec;
    add_edge({body_id(c.from.instance, fs.find_port(c.from.port)->body), body_id(c.to.instance, ts.find_port(c.to.port)->body), nullptr, -1});
  }

  // The root body: the body of the root module that no internal joint moves.
  const auto& root_spec = *insts[static_cast<std::size_t>(a.root())].spec;
  int root_body = -1;
  for (const auto& b : root_spec.bodies) {
    bool is_child = false;
    for (const auto& j : root_spec.joints) is_child = is_child || j.child_body == b.name;
    if (!is_child) {
      root_body = body_id(a.root(), b.name);
      break;
    }
  }

  std::vector<Joint> joints;
  std::vector<Pose> X;  // zero-configuration world pose of every joint frame
  std::vector<int> link_of(bodies.size(), -2);
  std::function<void(int, int)> visit = [&](int body, int link) {
    link_of[static_cast<std::size_t>(body)] = link;
    for (const Edge& e : adj[static_cast<std::size_t>(body)]) {
      int other = e.a == body ? e.b : e.a;
      if (link_of[static_cast<std::size_t>(other)] != -2) continue;
      if (!e.joint) {
        visit(other, link);
        continue;
      }
      const auto& inst = insts[static_cast<std::size_t>(e.instance)];
      const Pose& Wm = W[static_cast<std::size_t>(e.instance)];
      Joint j;
      j.name = inst.spec->joints.size() == 1 ? inst.name : inst.name + "." + e.joint->name;
      j.type = e.joint->type;
      j.parent = link;
      // Mounted the other way round, the housing moves relative to the flange: same line,
      // opposite sense, so q keeps the meaning of the drive reading and its limits.
      double sense = e.a == body ? 1.0 : -1.0;
      j.axis = sense * e.joint->axis;
      j.lower = e.joint->lower;
      j.upper = e.joint->upper;
      Pose Xi{Wm.R, Wm * e.joint->origin};
      Pose Xp = link < 0 ? Pose{} : X[static_cast<std::size_t>(link)];
      j.origin = Xp.inverse() * Xi;
      if (joints.size() == static_cast<std::size_t>(kMaxJoints))
        throw KinematicsError(src, "more than " + std::to_string(kMaxJoints) + " joints");
      joints.push_back(j);
      X.push_back(Xi);
      visit(other, static_cast<int>(joints.size()) - 1);
    }
  };
  visit(root_body, -1);

  // Masses per moving body; the base's mass does not enter the dynamics.
  std::vector<Visual> visuals;
  for (std::size_t b = 0; b < bodies.size(); ++b) {
    int link = link_of[b];
    const auto& inst = insts[static_cast<std::size_t>(bodies[b].instance)];
    const BodySpec& spec = inst.spec->bodies[static_cast<std::size_t>(bodies[b].body)];
    Pose Xl = link < 0 ? Pose{} : X[static_cast<std::size_t>(link)];
    Pose module_in_link = Xl.inverse() * W[static_cast<std::size_t>(bodies[b].instance)];
    if (link >= 0) detail::accumulate(joints[static_cast<std::size_t>(link)].link, spec.inertia, module_in_link);
    if (spec.geometry.shape != Geometry::Shape::none) {
      Visual v{link, spec.geometry};
      v.geometry.origin = module_in_link * spec.geometry.origin;
      visuals.push_back(v);
    }
  }

  Pose tool;
  int tool_parent = static_cast<int>(joints.size()) - 1;
  if (const auto& tm = a.tool()) {
    const auto& inst = insts[static_cast<std::size_t>(tm->at.instance)];
    const PortSpec* port = inst.spec->find_port(tm->at.port);
    tool_parent = link_of[static_cast<std::size_t>(body_id(tm->at.instance, port->body))];
    Pose Xl = tool_parent < 0 ? Pose{} : X[static_cast<std::size_t>(tool_parent)];
    tool = Xl.inverse() * W[static_cast<std::size_t>(tm->at.instance)] * port->frame * tm->offset;
  } else if (!joints.empty()) {
    tool = Pose{};
  }
  RobotModel model(a.name(), std::move(joints), tool, Vector3(0, 0, -9.81), tool_parent);
  model.visuals() = std::move(visuals);
  return model;
}

}  // namespace cellvisor::kinematics
