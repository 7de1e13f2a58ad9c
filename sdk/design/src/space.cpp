#include "cellvisor/design/space.hpp"

#include <cmath>
#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>
#include <numbers>

namespace cellvisor::design {

using nlohmann::json;

namespace {

// True when turning what follows the module's out port about its z axis only shifts the zero of
// a revolute joint: the out port's body is moved by a revolute joint along that axis.
bool turns_about_out_axis(const kin::ModuleSpec& m) {
  const kin::PortSpec* out = m.find_port("out");
  for (const auto& j : m.joints)
    if (j.child_body == out->body)
      return j.type == kin::JointType::revolute &&
             std::abs(std::abs(j.axis.dot(out->frame.R.col(2))) - 1.0) < 1e-9 &&
             (out->frame.p - j.origin).cross(j.axis).norm() < 1e-9;
  return false;
}

std::string degrees(double a) {
  const long d = std::lround(a * 180.0 / std::numbers::pi);
  return std::to_string(d);
}

}  // namespace

SearchSpace::SearchSpace(const Inventory& inv) : inventory_(&inv) {
  lightest_tool_ = 1e9;
  for (const auto& [name, n] : inv.counts) {
    if (n <= 0) continue;
    const auto& spec = inv.spec(name);
    switch (role_of(spec)) {
      case ModuleRole::joint:
        joints_.push_back(name);
        joint_series_.push_back(spec.series);
        joint_revolute_.push_back(turns_about_out_axis(spec));
        break;
      case ModuleRole::straight_link: {
        bool is_adapter = false;
        for (const auto& a : inv.adapters) is_adapter = is_adapter || a.module == name;
        if (!is_adapter) {
          straights_.push_back(name);
          straight_series_.push_back(spec.series);
        }
        break;
      }
      case ModuleRole::tool:
        lightest_tool_ = std::min(lightest_tool_, spec.mass());
        break;
      default:
        break;
    }
  }
  const auto A = static_cast<std::int8_t>(inv.angles.size());
  const auto S = static_cast<std::int8_t>(straights_.size());
  for (int rev = 0; rev < 2; ++rev) {
    auto& list = rev ? connectors_revolute_ : connectors_all_;
    for (std::int8_t bo = -1; bo < (rev ? 1 : A); ++bo)
      for (std::int8_t st = -1; st < S; ++st)
        for (std::int8_t bi = -1; bi < A; ++bi) {
          if (bo < 0 && st < 0 && bi < 0) continue;   // joint modules never join directly
          if (bo >= 0 && st < 0 && bi < 0) continue;  // one bend alone is written as the second
          // After a revolute joint, a first turn is only a zero offset (see the header).
          if (rev && bo < 0 && bi > 0) continue;
          list.push_back({bo, st, bi});
        }
  }
}

void SearchSpace::set_base_offsets(std::vector<kin::Vector3> offsets) {
  if (offsets.empty()) offsets.push_back(kin::Vector3::Zero());
  base_offsets_ = std::move(offsets);
}

int SearchSpace::connector_options(int joint) const {
  return static_cast<int>(joint_revolute_[static_cast<std::size_t>(joint)]
                              ? connectors_revolute_.size()
                              : connectors_all_.size());
}

void SearchSpace::set_connector(Stage& s, int option) const {
  const auto& list =
      joint_revolute_[static_cast<std::size_t>(s.joint)] ? connectors_revolute_ : connectors_all_;
  const Connector& c = list[static_cast<std::size_t>(option)];
  s.bend_out = c.bend_out;
  s.straight = c.straight;
  s.bend_in = c.bend_in;
}

Design SearchSpace::canonical(Design d) const {
  d.joints = std::clamp(d.joints, 1, kMaxStages);
  d.base = std::clamp(d.base, 0, static_cast<int>(base_offsets_.size()) - 1);
  for (int i = 0; i < kMaxStages; ++i) {
    Stage& s = d.stages[static_cast<std::size_t>(i)];
    if (i >= d.joints) {
      s = Stage{};
      continue;
    }
    if (i == d.joints - 1) {
      s.bend_out = s.straight = s.bend_in = -1;
      continue;
    }
    if (s.joint < 0 || s.joint >= static_cast<int>(joints_.size())) continue;  // not drawn yet
    if (s.bend_out >= 0 && s.straight < 0 && s.bend_in < 0) std::swap(s.bend_out, s.bend_in);
    if (joint_revolute_[static_cast<std::size_t>(s.joint)]) {
      if (s.bend_out > 0) s.bend_out = 0;
      if (s.bend_out < 0 && s.bend_in > 0) s.bend_in = 0;
    }
    if (s.bend_out < 0 && s.straight < 0 && s.bend_in < 0) {
      if (straights_.empty())
        s.bend_in = 0;
      else
        s.straight = 0;
    }
  }
  return d;
}

std::string SearchSpace::bend_for(int series) const {
  for (const auto& [name, n] : inventory_->counts)
    if (n > 0 && role_of(inventory_->spec(name)) == ModuleRole::bend_link &&
        inventory_->spec(name).series == series)
      return name;
  return {};
}

std::string SearchSpace::tool_for(int series) const {
  for (const auto& [name, n] : inventory_->counts)
    if (n > 0 && role_of(inventory_->spec(name)) == ModuleRole::tool &&
        inventory_->spec(name).series == series)
      return name;
  return {};
}

std::string SearchSpace::adapter(int from, int to) const {
  for (const auto& a : inventory_->adapters)
    if (a.from == from && a.to == to) return a.module;
  return {};
}

bool SearchSpace::build(const Design& d, int stages, bool with_tool, std::vector<Part>& out,
                        std::string& why) const {
  out.clear();
  const Inventory& inv = *inventory_;
  std::map<std::string, int> used;
  int series = inv.spec(inv.base).series;
  int counter = 0;
  auto add = [&](const std::string& prefix, const std::string& module, double angle) {
    if (++used[module] > inv.available(module)) {
      why = "inventory: needs " + std::to_string(used[module]) + " " + module + ", " +
            std::to_string(inv.available(module)) + " available";
      return false;
    }
    out.push_back({prefix + std::to_string(++counter), module, angle});
    return true;
  };
  auto enter = [&](int next, const std::string& what) {
    if (next == series) return true;
    if (next > series) {
      why = what + " of series " + std::to_string(next) + " after series " +
            std::to_string(series) + " (the series never rises along the chain)";
      return false;
    }
    const std::string a = adapter(series, next);
    if (a.empty()) {
      why = "no adapter from series " + std::to_string(series) + " to " + std::to_string(next);
      return false;
    }
    if (!add("adapter", a, 0.0)) return false;
    series = next;
    return true;
  };
  auto bend = [&](double angle) {
    const std::string b = bend_for(series);
    if (b.empty()) {
      why = "no angular link of series " + std::to_string(series) + " in the inventory";
      return false;
    }
    return add("bend", b, angle);
  };
  const auto& angles = inv.angles;
  if (d.base < 0 || d.base >= static_cast<int>(base_offsets_.size())) {
    why = "no base placement " + std::to_string(d.base);
    return false;
  }
  out.push_back({"base", inv.base, 0.0});
  for (int i = 0; i < stages && i < d.joints; ++i) {
    const Stage& s = d.stages[static_cast<std::size_t>(i)];
    if (s.joint < 0 || s.joint >= static_cast<int>(joints_.size())) {
      why = "stage " + std::to_string(i + 1) + " has no joint";
      return false;
    }
    const std::string& jm = joints_[static_cast<std::size_t>(s.joint)];
    if (!enter(joint_series_[static_cast<std::size_t>(s.joint)], jm)) return false;
    if (!add("j", jm, 0.0)) return false;
    if (i == d.joints - 1) break;
    if (s.bend_out >= 0 && !bend(angles[static_cast<std::size_t>(s.bend_out)])) return false;
    if (s.straight >= 0) {
      const std::string& sm = straights_[static_cast<std::size_t>(s.straight)];
      if (!enter(straight_series_[static_cast<std::size_t>(s.straight)], sm) ||
          !add("link", sm, 0.0))
        return false;
    }
    if (s.bend_in >= 0 && !bend(angles[static_cast<std::size_t>(s.bend_in)])) return false;
  }
  if (with_tool) {
    std::string t = tool_for(series);
    for (int lower = series - 1; t.empty() && lower > 0; --lower)
      if (!adapter(series, lower).empty() && !tool_for(lower).empty()) {
        if (!enter(lower, "tool")) return false;
        t = tool_for(lower);
      }
    if (t.empty()) {
      why = "no tool of series " + std::to_string(series) + " in the inventory";
      return false;
    }
    if (!add("tool", t, 0.0)) return false;
  }
  return true;
}

Composition SearchSpace::check(const Design& d) const {
  std::vector<Part> parts;
  Composition c;
  c.ok = build(d, d.joints, true, parts, c.reason);
  return c;
}

Composition SearchSpace::check_prefix(const Design& d, int stages) const {
  std::vector<Part> parts;
  Composition c;
  c.ok = build(d, stages, false, parts, c.reason);
  return c;
}

std::vector<SearchSpace::Part> SearchSpace::parts(const Design& d) const {
  std::vector<Part> out;
  std::string why;
  if (!build(d, d.joints, true, out, why)) out.clear();
  return out;
}

double SearchSpace::mass(const Design& d) const {
  double m = 0;
  const auto p = parts(d);
  for (std::size_t i = 1; i < p.size(); ++i) m += inventory_->spec(p[i].module).mass();
  return m;
}

double SearchSpace::prefix_mass(const Design& d, int stages) const {
  std::vector<Part> p;
  std::string why;
  build(d, stages, false, p, why);
  double m = 0;
  for (std::size_t i = 1; i < p.size(); ++i) m += inventory_->spec(p[i].module).mass();
  return m;
}

std::uint64_t SearchSpace::count(int n) const {
  std::uint64_t c = 0;
  enumerate(
      n, [&](const Design&) { return ++c, true; }, [](const Design&, int) { return false; });
  return c;
}

std::uint64_t SearchSpace::size() const {
  std::uint64_t c = 0;
  for (int n = inventory_->min_joints; n <= inventory_->max_joints; ++n) c += count(n);
  return c;
}

json SearchSpace::to_assembly(const Design& d, const std::string& name,
                              const std::string& catalog_ref) const {
  const auto p = parts(d);
  json mods = json::object(), conns = json::array();
  for (std::size_t i = 0; i < p.size(); ++i) {
    mods[p[i].instance] = p[i].module;
    if (i == 0) continue;
    const auto& prev = inventory_->spec(p[i - 1].module);
    const std::string from_port = i == 1 ? prev.ports.front().name : "out";
    json c = {{"from", p[i - 1].instance + "." + from_port}, {"to", p[i].instance + ".in"}};
    if (p[i].angle != 0.0) c["angle"] = p[i].angle;
    conns.push_back(c);
  }
  std::string tcp;
  for (const auto& port : inventory_->spec(p.back().module).ports)
    if (port.name != "in") tcp = port.name;
  const kin::Vector3& b = base_offsets_[static_cast<std::size_t>(d.base)];
  return json{{"assembly", name},
              {"description", describe(d)},
              {"catalog", catalog_ref},
              {"root", "base"},
              {"base", {{"xyz", {b.x(), b.y(), b.z()}}, {"rpy", {0, 0, 0}}}},
              {"modules", mods},
              {"connections", conns},
              {"tool", {{"at", p.back().instance + "." + tcp}}}};
}

std::string SearchSpace::key(const Design& d) const {
  std::string k = std::to_string(d.base) + ":";
  for (int i = 0; i < d.joints; ++i) {
    const Stage& s = d.stages[static_cast<std::size_t>(i)];
    k += std::to_string(s.joint) + "." + std::to_string(s.bend_out) + "." +
         std::to_string(s.straight) + "." + std::to_string(s.bend_in) +
         (i + 1 < d.joints ? "/" : "");
  }
  return k;
}

std::string SearchSpace::describe(const Design& d) const {
  std::string out;
  if (base_offsets_.size() > 1 && d.base >= 0 && d.base < static_cast<int>(base_offsets_.size())) {
    const kin::Vector3& b = base_offsets_[static_cast<std::size_t>(d.base)];
    char buf[96];
    std::snprintf(buf, sizeof buf, "base at [%.3f, %.3f, %.3f] | ", b.x(), b.y(), b.z());
    out += buf;
  }
  for (int i = 0; i < d.joints; ++i) {
    const Stage& s = d.stages[static_cast<std::size_t>(i)];
    if (s.joint < 0 || s.joint >= static_cast<int>(joints_.size())) return out + "?";
    out += joints_[static_cast<std::size_t>(s.joint)];
    if (i == d.joints - 1) break;
    out += " |";
    if (s.bend_out >= 0)
      out += " bend(" + degrees(inventory_->angles[static_cast<std::size_t>(s.bend_out)]) + ")";
    if (s.straight >= 0) out += " " + straights_[static_cast<std::size_t>(s.straight)];
    if (s.bend_in >= 0)
      out += " bend(" + degrees(inventory_->angles[static_cast<std::size_t>(s.bend_in)]) + ")";
    out += " | ";
  }
  return out;
}

}  // namespace cellvisor::design
