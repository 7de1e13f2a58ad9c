#include "cellvisor/kinematics/catalog.hpp"

#include <set>

#include "cellvisor/kinematics/located_json.hpp"

namespace cellvisor::kinematics {

using namespace located;

const PortSpec* ModuleSpec::find_port(const std::string& port) const {
  for (const auto& p : ports)
    if (p.name == port) return &p;
  return nullptr;
}

int ModuleSpec::body_index(const std::string& body) const {
  for (std::size_t i = 0; i < bodies.size(); ++i)
    if (bodies[i].name == body) return static_cast<int>(i);
  return -1;
}

double ModuleSpec::mass() const {
  double m = 0;
  for (const auto& b : bodies) m += b.inertia.mass;
  return m;
}

namespace {

Geometry read_geometry(const json& j, const std::string& src, const std::string& ptr) {
  require_object(j, src, ptr);
  Geometry g;
  g.origin = pose(j, src, ptr);
  if (auto* c = optional_member(j, "cylinder")) {
    auto cp = child(ptr, "cylinder");
    g.shape = Geometry::Shape::cylinder;
    g.size = {number(member(*c, "radius", src, cp), src, child(cp, "radius")),
              number(member(*c, "length", src, cp), src, child(cp, "length")), 0.0};
  } else if (auto* b = optional_member(j, "box")) {
    g.shape = Geometry::Shape::box;
    g.size = vec3(*b, src, child(ptr, "box"));
  } else {
    throw KinematicsError(at(src, ptr), "geometry needs \"cylinder\" or \"box\"");
  }
  if ((g.size.array() < 0).any()) throw KinematicsError(at(src, ptr), "negative geometry size");
  return g;
}

ModuleSpec read_module(const std::string& name, const json& m, const std::string& src, const std::string& ptr) {
  require_object(m, src, ptr);
  ModuleSpec spec;
  spec.name = name;
  spec.family = string(member(m, "family", src, ptr), src, child(ptr, "family"));
  static const std::set<std::string> families{"base",         "revolute_actuator", "prismatic_actuator",
                                              "wrist",        "passive_rotary",    "passive_pivot",
                                              "spherical_joint", "gripper",        "link",
                                              "linear_slide",      "platform"};
  if (!families.count(spec.family)) throw KinematicsError(at(src, child(ptr, "family")), "unknown module family \"" + spec.family + "\"");
  if (auto* s = optional_member(m, "series")) {
    // Compared as read: a number far outside int (1e40) must be refused, not cast.
    const double series = number(*s, src, child(ptr, "series"));
    if (series != 70 && series != 90) throw KinematicsError(at(src, child(ptr, "series")), "series must be 70 or 90");
    spec.series = static_cast<int>(series);
  }

  auto bptr = child(ptr, "bodies");
  const json& bodies = member(m, "bodies", src, ptr);
  require_object(bodies, src, bptr);
  if (bodies.empty()) throw KinematicsError(at(src, bptr), "a module needs at least one body");
  for (auto it = bodies.begin(); it != bodies.end(); ++it) {
    auto p = child(bptr, it.key());
    require_object(*it, src, p);
    BodySpec b;
    b.name = it.key();
    b.inertia.mass = number(member(*it, "mass", src, p), src, child(p, "mass"));
    if (b.inertia.mass < 0) throw KinematicsError(at(src, child(p, "mass")), "mass must not be negative");
    if (auto* c = optional_member(*it, "com")) b.inertia.com = vec3(*c, src, child(p, "com"));
    if (auto* i = optional_member(*it, "inertia")) b.inertia.about_com = inertia6(*i, src, child(p, "inertia"));
    if (auto* g = optional_member(*it, "geometry")) b.geometry = read_geometry(*g, src, child(p, "geometry"));
    spec.bodies.push_back(std::move(b));
  }

  if (auto* joints = optional_member(m, "joints")) {
    auto jptr = child(ptr, "joints");
    require_object(*joints, src, jptr);
    for (auto it = joints->begin(); it != joints->end(); ++it) {
      auto p = child(jptr, it.key());
      JointSpec j;
      j.name = it.key();
      std::string type = string(member(*it, "type", src, p), src, child(p, "type"));
      if (type == "revolute") j.type = JointType::revolute;
      else if (type == "prismatic") j.type = JointType::prismatic;
      else throw KinematicsError(at(src, child(p, "type")), "joint type must be \"revolute\" or \"prismatic\"");
      j.parent_body = string(member(*it, "parent", src, p), src, child(p, "parent"));
      j.child_body = string(member(*it, "child", src, p), src, child(p, "child"));
      for (const auto* b : {&j.parent_body, &j.child_body})
        if (spec.body_index(*b) < 0)
          throw KinematicsError(at(src, child(p, b == &j.parent_body ? "parent" : "child")), "no body \"" + *b + "\" in module \"" + name + "\"");
      if (j.parent_body == j.child_body) throw KinematicsError(at(src, p), "joint connects a body to itself");
      if (auto* o = optional_member(*it, "origin")) j.origin = vec3(*o, src, child(p, "origin"));
      j.axis = unit_vec3(member(*it, "axis", src, p), src, child(p, "axis"));
      std::tie(j.lower, j.upper) = limits(member(*it, "limits", src, p), src, child(p, "limits"));
      if (auto* v = optional_member(*it, "velocity")) j.max_velocity = number(*v, src, child(p, "velocity"));
      if (auto* e = optional_member(*it, "effort")) j.max_effort = number(*e, src, child(p, "effort"));
      if (auto* a = optional_member(*it, "actuated")) {
        if (!a->is_boolean()) throw KinematicsError(at(src, child(p, "actuated")), "expected true or false");
        j.actuated = a->get<bool>();
      }
      spec.joints.push_back(std::move(j));
    }
  }
  // Bodies and joints of one module must form a tree (a module is an open chain by itself).
  if (spec.joints.size() + 1 != spec.bodies.size())
    throw KinematicsError(at(src, ptr), "a module with " + std::to_string(spec.bodies.size()) + " bodies needs " +
                                            std::to_string(spec.bodies.size() - 1) + " joints, has " +
                                            std::to_string(spec.joints.size()));

  auto pptr = child(ptr, "ports");
  const json& ports = member(m, "ports", src, ptr);
  require_object(ports, src, pptr);
  if (ports.empty()) throw KinematicsError(at(src, pptr), "a module needs at least one port");
  for (auto it = ports.begin(); it != ports.end(); ++it) {
    auto p = child(pptr, it.key());
    PortSpec port;
    port.name = it.key();
    port.body = string(member(*it, "body", src, p), src, child(p, "body"));
    if (spec.body_index(port.body) < 0) throw KinematicsError(at(src, child(p, "body")), "no body \"" + port.body + "\" in module \"" + name + "\"");
    port.frame = pose(*it, src, p);
    spec.ports.push_back(std::move(port));
  }
  return spec;
}

}  // namespace

ModuleCatalog ModuleCatalog::from_json(const json& doc, const std::string& source) {
  ModuleCatalog cat;
  cat.source_ = source;
  const json& modules = member(doc, "modules", source, "");
  require_object(modules, source, "/modules");
  for (auto it = modules.begin(); it != modules.end(); ++it)
    cat.modules_.emplace(it.key(), read_module(it.key(), *it, source, child("/modules", it.key())));
  return cat;
}

ModuleCatalog ModuleCatalog::load_file(const std::filesystem::path& path) {
  return from_json(read_file(path.string()), path.string());
}

const ModuleSpec* ModuleCatalog::find(const std::string& module) const {
  auto it = modules_.find(module);
  return it == modules_.end() ? nullptr : &it->second;
}

}  // namespace cellvisor::kinematics
