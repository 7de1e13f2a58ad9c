#include "cellvisor/design/task.hpp"

#include <cmath>
#include <nlohmann/json.hpp>
#include <numbers>
#include <set>

#include "cellvisor/kinematics/error.hpp"
#include "cellvisor/kinematics/located_json.hpp"

namespace cellvisor::design {

using kin::KinematicsError;
using nlohmann::json;
namespace d = kin::located;

namespace {

void only_keys(const json& obj, std::initializer_list<const char*> keys, const std::string& src,
               const std::string& ptr) {
  d::require_object(obj, src, ptr);
  for (const auto& [k, v] : obj.items()) {
    bool known = false;
    for (const char* key : keys) known = known || k == key;
    if (!known) throw KinematicsError(d::at(src, d::child(ptr, k)), "unknown member \"" + k + "\"");
  }
}

double positive(const json& j, const std::string& src, const std::string& ptr,
                bool allow_zero = false) {
  double v = d::number(j, src, ptr);
  if (allow_zero ? v < 0 : v <= 0)
    throw KinematicsError(d::at(src, ptr),
                          allow_zero ? "must not be negative" : "must be positive");
  return v;
}

int integer(const json& j, const std::string& src, const std::string& ptr, int lo, int hi) {
  if (!j.is_number_integer() && !j.is_number_unsigned())
    throw KinematicsError(d::at(src, ptr), "expected an integer");
  // Compared as read: a count far outside int is refused, never cast.
  if (j.is_number_unsigned() ? j.get<std::uint64_t>() > static_cast<std::uint64_t>(hi)
                             : (j.get<std::int64_t>() < lo || j.get<std::int64_t>() > hi))
    throw KinematicsError(d::at(src, ptr),
                          "must be between " + std::to_string(lo) + " and " + std::to_string(hi));
  return static_cast<int>(j.get<std::int64_t>());
}

kin::Pose interpolate(const kin::Pose& a, const kin::Pose& b, double s) {
  return {kin::slerp(a.R, b.R, s), a.p + s * (b.p - a.p)};
}

}  // namespace

Task Task::from_json(const json& doc, const std::string& src) {
  only_keys(doc,
            {"$schema", "task", "description", "poses", "paths", "base", "payload", "tool_wrench",
             "keep_out", "objective", "ik_attempts"},
            src, "");
  Task t;
  t.source = src;
  t.name = d::string(d::member(doc, "task", src, ""), src, "/task");
  const json& poses = d::member(doc, "poses", src, "");
  if (!poses.is_array() || poses.empty())
    throw KinematicsError(d::at(src, "/poses"), "expected a non-empty array of poses");
  std::set<std::string> names;
  for (std::size_t i = 0; i < poses.size(); ++i) {
    const std::string p = d::child("/poses", i);
    const json& j = poses[i];
    only_keys(
        j, {"name", "xyz", "rpy", "position_tolerance", "orientation_tolerance", "position_only"},
        src, p);
    TaskPose tp;
    tp.name = d::string(d::member(j, "name", src, p), src, d::child(p, "name"));
    if (!names.insert(tp.name).second)
      throw KinematicsError(d::at(src, d::child(p, "name")),
                            "a second pose named \"" + tp.name + "\"");
    d::member(j, "xyz", src, p);
    tp.pose = d::pose(j, src, p);
    if (auto* v = d::optional_member(j, "position_tolerance"))
      tp.position_tolerance = positive(*v, src, d::child(p, "position_tolerance"));
    if (auto* v = d::optional_member(j, "orientation_tolerance"))
      tp.orientation_tolerance = positive(*v, src, d::child(p, "orientation_tolerance"));
    if (auto* v = d::optional_member(j, "position_only")) {
      if (!v->is_boolean())
        throw KinematicsError(d::at(src, d::child(p, "position_only")), "expected true or false");
      tp.position_only = v->get<bool>();
    }
    t.poses.push_back(tp);
  }
  t.declared_poses = static_cast<int>(t.poses.size());
  if (auto* paths = d::optional_member(doc, "paths")) {
    if (!paths->is_array()) throw KinematicsError(d::at(src, "/paths"), "expected an array");
    for (std::size_t i = 0; i < paths->size(); ++i) {
      const std::string p = d::child("/paths", i);
      const json& j = (*paths)[i];
      only_keys(j, {"from", "to", "samples"}, src, p);
      auto find = [&](const char* key) {
        const std::string n = d::string(d::member(j, key, src, p), src, d::child(p, key));
        for (int k = 0; k < t.declared_poses; ++k)
          if (t.poses[static_cast<std::size_t>(k)].name == n) return k;
        throw KinematicsError(d::at(src, d::child(p, key)), "no pose \"" + n + "\"");
      };
      const int a = find("from"), b = find("to");
      int samples = 3;
      if (auto* s = d::optional_member(j, "samples"))
        samples = integer(*s, src, d::child(p, "samples"), 1, 100);
      const TaskPose from = t.poses[static_cast<std::size_t>(a)],
                     to = t.poses[static_cast<std::size_t>(b)];
      for (int k = 1; k <= samples; ++k) {
        TaskPose tp = from;
        tp.name = from.name + "->" + to.name + "#" + std::to_string(k);
        tp.pose = interpolate(from.pose, to.pose, double(k) / (samples + 1));
        tp.position_tolerance = std::max(from.position_tolerance, to.position_tolerance);
        tp.orientation_tolerance = std::max(from.orientation_tolerance, to.orientation_tolerance);
        tp.position_only = from.position_only && to.position_only;
        t.poses.push_back(tp);
      }
    }
  }
  if (auto* b = d::optional_member(doc, "base")) {
    only_keys(*b, {"xyz", "rpy", "search"}, src, "/base");
    t.base = d::pose(*b, src, "/base");
    if (auto* box = d::optional_member(*b, "search")) {
      const std::string p = "/base/search";
      only_keys(*box, {"min", "max", "steps"}, src, p);
      const kin::Vector3 lo = d::vec3(d::member(*box, "min", src, p), src, p + "/min");
      const kin::Vector3 hi = d::vec3(d::member(*box, "max", src, p), src, p + "/max");
      const json& steps = d::member(*box, "steps", src, p);
      if (!steps.is_array() || steps.size() != 3)
        throw KinematicsError(d::at(src, p + "/steps"), "expected an array of 3 integers");
      int n[3];
      for (std::size_t k = 0; k < 3; ++k) {
        n[k] = integer(steps[k], src, d::child(p + "/steps", k), 1, 64);
        if (hi[static_cast<int>(k)] < lo[static_cast<int>(k)])
          throw KinematicsError(d::at(src, p + "/max"), "each max must not be below its min");
      }
      if (n[0] * n[1] * n[2] > 64)
        throw KinematicsError(d::at(src, p + "/steps"), "at most 64 base placements");
      t.base_offsets.clear();
      for (int i = 0; i < n[0]; ++i)
        for (int j = 0; j < n[1]; ++j)
          for (int k = 0; k < n[2]; ++k) {
            kin::Vector3 v;
            const int idx[3] = {i, j, k};
            for (int a = 0; a < 3; ++a)
              v[a] = n[a] == 1 ? lo[a] : lo[a] + (hi[a] - lo[a]) * idx[a] / (n[a] - 1);
            t.base_offsets.push_back(v);
          }
    }
  }
  if (auto* pl = d::optional_member(doc, "payload")) {
    only_keys(*pl, {"mass", "com"}, src, "/payload");
    t.payload_mass = positive(d::member(*pl, "mass", src, "/payload"), src, "/payload/mass", true);
    if (auto* c = d::optional_member(*pl, "com")) t.payload_com = d::vec3(*c, src, "/payload/com");
  }
  if (auto* w = d::optional_member(doc, "tool_wrench")) {
    only_keys(*w, {"force", "torque"}, src, "/tool_wrench");
    if (auto* f = d::optional_member(*w, "force"))
      t.tool_wrench.force = d::vec3(*f, src, "/tool_wrench/force");
    if (auto* m = d::optional_member(*w, "torque"))
      t.tool_wrench.torque = d::vec3(*m, src, "/tool_wrench/torque");
  }
  if (auto* ko = d::optional_member(doc, "keep_out")) {
    if (!ko->is_array()) throw KinematicsError(d::at(src, "/keep_out"), "expected an array");
    for (std::size_t i = 0; i < ko->size(); ++i) {
      const std::string p = d::child("/keep_out", i);
      only_keys((*ko)[i], {"name", "min", "max"}, src, p);
      KeepOutBox box;
      box.name = d::string(d::member((*ko)[i], "name", src, p), src, d::child(p, "name"));
      box.min = d::vec3(d::member((*ko)[i], "min", src, p), src, d::child(p, "min"));
      box.max = d::vec3(d::member((*ko)[i], "max", src, p), src, d::child(p, "max"));
      for (int k = 0; k < 3; ++k)
        if (!(box.min[k] < box.max[k]))
          throw KinematicsError(d::at(src, d::child(p, "max")), "each max must be above its min");
      t.keep_out.push_back(box);
    }
  }
  if (auto* o = d::optional_member(doc, "objective")) {
    only_keys(*o, {"actuators", "mass", "dexterity", "torque"}, src, "/objective");
    auto w = [&](const char* k, double& out) {
      if (auto* v = d::optional_member(*o, k))
        out = positive(*v, src, d::child("/objective", k), true);
    };
    w("actuators", t.objective.actuators);
    w("mass", t.objective.mass);
    w("dexterity", t.objective.dexterity);
    w("torque", t.objective.torque);
  }
  if (auto* a = d::optional_member(doc, "ik_attempts"))
    t.ik_attempts = integer(*a, src, "/ik_attempts", 1, 1000);
  return t;
}

Task Task::load_file(const std::filesystem::path& path) {
  return from_json(d::read_file(path.string()), path.string());
}

ModuleRole role_of(const kin::ModuleSpec& m) {
  if (m.family == "base") return m.ports.size() == 1 ? ModuleRole::base : ModuleRole::unused;
  if (m.family == "gripper") return ModuleRole::tool;
  const bool two_ports = m.find_port("in") && m.find_port("out") && m.ports.size() == 2;
  if (!two_ports) return ModuleRole::unused;
  if (!m.joints.empty()) {
    for (const auto& j : m.joints)
      if (!j.actuated) return ModuleRole::unused;  // an open chain has no driver for it
    return ModuleRole::joint;
  }
  const kin::Vector3 out_z = m.find_port("out")->frame.R.col(2);
  const kin::Vector3 in_z = -m.find_port("in")->frame.R.col(2);
  if (out_z.dot(in_z) > 1.0 - 1e-9) return ModuleRole::straight_link;
  if (std::abs(out_z.dot(in_z)) < 1e-9) return ModuleRole::bend_link;
  return ModuleRole::unused;
}

Inventory Inventory::from_json(const json& doc, const std::string& src,
                               const std::filesystem::path& base_dir,
                               std::shared_ptr<const kin::ModuleCatalog> catalog) {
  only_keys(
      doc,
      {"$schema", "inventory", "description", "catalog", "base", "modules", "adapters", "rules"},
      src, "");
  Inventory inv;
  inv.source = src;
  inv.name = d::string(d::member(doc, "inventory", src, ""), src, "/inventory");
  const std::string cat = d::string(d::member(doc, "catalog", src, ""), src, "/catalog");
  inv.catalog_path = base_dir / cat;
  if (catalog) {
    inv.catalog = std::move(catalog);
  } else {
    try {
      inv.catalog =
          std::make_shared<kin::ModuleCatalog>(kin::ModuleCatalog::load_file(inv.catalog_path));
    } catch (const KinematicsError& e) {
      throw KinematicsError(d::at(src, "/catalog"),
                            std::string("cannot load catalog: ") + e.what());
    }
  }
  auto known = [&](const std::string& name, const std::string& ptr) -> const kin::ModuleSpec& {
    const kin::ModuleSpec* s = inv.catalog->find(name);
    if (!s)
      throw KinematicsError(d::at(src, ptr),
                            "no module \"" + name + "\" in catalog " + inv.catalog->source());
    return *s;
  };
  const json& mods = d::member(doc, "modules", src, "");
  d::require_object(mods, src, "/modules");
  for (const auto& [name, count] : mods.items()) {
    const std::string p = d::child("/modules", name);
    const auto& spec = known(name, p);
    if (role_of(spec) == ModuleRole::unused)
      throw KinematicsError(d::at(src, p),
                            "module \"" + name + "\" (" + spec.family +
                                ") cannot take part in a serial chain of the search space");
    inv.counts[name] = integer(count, src, p, 0, 1000);
  }
  inv.base = d::string(d::member(doc, "base", src, ""), src, "/base");
  if (role_of(known(inv.base, "/base")) != ModuleRole::base)
    throw KinematicsError(d::at(src, "/base"),
                          "module \"" + inv.base + "\" is not a base with one port");
  if (auto* ads = d::optional_member(doc, "adapters")) {
    if (!ads->is_array()) throw KinematicsError(d::at(src, "/adapters"), "expected an array");
    for (std::size_t i = 0; i < ads->size(); ++i) {
      const std::string p = d::child("/adapters", i);
      only_keys((*ads)[i], {"from", "to", "module"}, src, p);
      Adapter a;
      a.from = integer(d::member((*ads)[i], "from", src, p), src, d::child(p, "from"), 1, 1000);
      a.to = integer(d::member((*ads)[i], "to", src, p), src, d::child(p, "to"), 1, 1000);
      a.module = d::string(d::member((*ads)[i], "module", src, p), src, d::child(p, "module"));
      if (role_of(known(a.module, d::child(p, "module"))) != ModuleRole::straight_link)
        throw KinematicsError(d::at(src, d::child(p, "module")),
                              "an adapter must be a straight link");
      if (!inv.counts.count(a.module))
        throw KinematicsError(d::at(src, d::child(p, "module")),
                              "adapter \"" + a.module + "\" is not in /modules");
      inv.adapters.push_back(a);
    }
  }
  if (auto* r = d::optional_member(doc, "rules")) {
    only_keys(*r, {"min_joints", "max_joints", "angles_deg"}, src, "/rules");
    if (auto* v = d::optional_member(*r, "min_joints"))
      inv.min_joints = integer(*v, src, "/rules/min_joints", 1, 8);
    if (auto* v = d::optional_member(*r, "max_joints"))
      inv.max_joints = integer(*v, src, "/rules/max_joints", 1, 8);
    if (inv.max_joints < inv.min_joints)
      throw KinematicsError(d::at(src, "/rules/max_joints"), "must not be below min_joints");
    if (auto* v = d::optional_member(*r, "angles_deg")) {
      if (!v->is_array() || v->empty() || v->size() > 8)
        throw KinematicsError(d::at(src, "/rules/angles_deg"),
                              "expected an array of 1 to 8 angles");
      inv.angles.clear();
      for (std::size_t i = 0; i < v->size(); ++i)
        inv.angles.push_back(d::number((*v)[i], src, d::child("/rules/angles_deg", i)) *
                             std::numbers::pi / 180.0);
    }
  }
  int joints = 0, tools = 0;
  for (const auto& [name, n] : inv.counts) {
    const ModuleRole role = role_of(inv.spec(name));
    joints += role == ModuleRole::joint ? n : 0;
    tools += role == ModuleRole::tool ? n : 0;
  }
  if (joints == 0) throw KinematicsError(d::at(src, "/modules"), "no joint module available");
  if (tools == 0) throw KinematicsError(d::at(src, "/modules"), "no tool (gripper) available");
  return inv;
}

Inventory Inventory::load_file(const std::filesystem::path& path) {
  return from_json(d::read_file(path.string()), path.string(), path.parent_path());
}

const kin::ModuleSpec& Inventory::spec(const std::string& module) const {
  return *catalog->find(module);
}

int Inventory::available(const std::string& module) const {
  auto it = counts.find(module);
  return it == counts.end() ? 0 : it->second;
}

json task_from_cell(const std::filesystem::path& cell_path, const std::string& device) {
  const std::string src = cell_path.string();
  const json cell = d::read_file(src);
  const json& devices = d::member(cell, "devices", src, "");
  const json& dev = d::member(devices, device, src, "/devices");
  const std::string dp = d::child("/devices", device);
  double approach = 0.1;
  if (auto* a = d::optional_member(dev, "approach_mm"))
    approach = d::number(*a, src, d::child(dp, "approach_mm")) / 1000.0;
  kin::Vector3 shift_dir(0, -1, 0);
  std::string shift_at;
  if (auto* s = d::optional_member(dev, "shift")) {
    if (auto* at = d::optional_member(*s, "at")) shift_at = d::string(*at, src, dp + "/shift/at");
    if (auto* dir = d::optional_member(*s, "direction"))
      shift_dir = d::vec3(*dir, src, dp + "/shift/direction").normalized();
  }
  kin::Pose base;
  if (auto* b = d::optional_member(dev, "base")) base = d::pose(*b, src, d::child(dp, "base"));
  const json* frames = d::optional_member(cell, "frames");
  auto frame = [&](const std::string& name, const std::string& ptr) {
    const json* f = frames ? d::optional_member(*frames, name) : nullptr;
    if (!f) throw KinematicsError(d::at(src, ptr), "no frame \"" + name + "\"");
    return d::pose(*f, src, d::child("/frames", name));
  };
  json poses = json::array();
  std::set<std::string> seen;
  auto add = [&](const std::string& name, const kin::Pose& p) {
    if (!seen.insert(name).second) return;
    poses.push_back({{"name", name},
                     {"xyz", d::to_json(p.p)},
                     {"rpy", d::to_json(p.rpy())},
                     {"position_tolerance", 1e-6},
                     {"orientation_tolerance", 1e-6}});
  };
  auto above = [&](kin::Pose p) {
    p.p.z() += approach;
    return p;
  };
  const json& transitions = d::member(d::member(cell, "net", src, ""), "transitions", src, "/net");
  for (const auto& [tname, t] : transitions.items()) {
    const json* todo = d::optional_member(t, "do");
    if (!todo || todo->value("device", "") != device) continue;
    const std::string ptr = "/net/transitions/" + tname + "/do";
    const std::string instr = todo->value("instruction", "");
    const json args = todo->value("args", json::object());
    std::string at =
        args.contains("at") && args["at"].is_string() ? args["at"].get<std::string>() : "";
    if (instr == "shift" && at.empty()) at = shift_at;
    if (at.empty()) continue;
    const kin::Pose f = frame(at, ptr + "/args/at");
    add(at + "+approach", above(f));
    add(at, f);
    if (instr == "shift") {
      kin::Pose next = f;
      next.p += shift_dir * (args.value("pitch_mm", 0.0) / 1000.0);
      add(at + "+pitch+approach", above(next));
      add(at + "+pitch", next);
    }
  }
  if (poses.empty())
    throw KinematicsError(d::at(src, "/net/transitions"),
                          "no instruction of device \"" + device + "\" names a frame");
  json task = {
      {"task", cell.value("cell", std::string("cell")) + "-" + device},
      {"description", "the frames device " + device + " of " + cell_path.filename().string() +
                          " must reach, with the approach poses above them"},
      {"poses", poses},
      {"base", d::pose_json(base)},
      {"payload", {{"mass", 0.5}, {"com", {0, 0, 0.03}}}}};
  return task;
}

}  // namespace cellvisor::design
