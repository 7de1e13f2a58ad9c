#include "cellvisor/kinematics/assembly.hpp"

#include <map>
#include <numeric>
#include <set>

#include "cellvisor/kinematics/located_json.hpp"

namespace cellvisor::kinematics {

using namespace located;

namespace {

bool is_joint_module(const ModuleSpec& m) { return !m.joints.empty(); }

struct UnionFind {
  std::vector<int> parent;
  explicit UnionFind(std::size_t n) : parent(n) { std::iota(parent.begin(), parent.end(), 0); }
  int find(int x) { return parent[static_cast<std::size_t>(x)] == x ? x : parent[static_cast<std::size_t>(x)] = find(parent[static_cast<std::size_t>(x)]); }
  bool unite(int a, int b) {
    a = find(a);
    b = find(b);
    if (a == b) return false;
    parent[static_cast<std::size_t>(a)] = b;
    return true;
  }
};

}  // namespace

int AssemblyIncidenceMatrix::find_instance(const std::string& name) const {
  for (std::size_t i = 0; i < instances_.size(); ++i)
    if (instances_[i].name == name) return static_cast<int>(i);
  return -1;
}

AssemblyIncidenceMatrix AssemblyIncidenceMatrix::from_json(const json& doc, const ModuleCatalog& catalog,
                                                           const std::string& src) {
  AssemblyIncidenceMatrix a;
  a.source_ = src;
  a.catalog_ = &catalog;
  require_object(doc, src, "");
  a.name_ = string(member(doc, "assembly", src, ""), src, "/assembly");

  const json& modules = member(doc, "modules", src, "");
  require_object(modules, src, "/modules");
  if (modules.empty()) throw KinematicsError(at(src, "/modules"), "an assembly needs at least one module");
  for (auto it = modules.begin(); it != modules.end(); ++it) {
    auto p = child("/modules", it.key());
    ModuleInstance inst;
    inst.name = it.key();
    inst.module = string(*it, src, p);
    inst.spec = catalog.find(inst.module);
    if (!inst.spec) throw KinematicsError(at(src, p), "no module \"" + inst.module + "\" in catalog " + catalog.source());
    a.instances_.push_back(std::move(inst));
  }

  std::string root = string(member(doc, "root", src, ""), src, "/root");
  a.root_ = a.find_instance(root);
  if (a.root_ < 0) throw KinematicsError(at(src, "/root"), "no module instance \"" + root + "\"");
  if (auto* b = optional_member(doc, "base")) a.base_ = pose(*b, src, "/base");
  if (auto* par = optional_member(doc, "parallel")) {
    if (!par->is_boolean()) throw KinematicsError(at(src, "/parallel"), "expected true or false");
    a.parallel_ = par->get<bool>();
  }

  auto port_ref = [&](const json& j, const std::string& p) {
    std::string text = string(j, src, p);
    auto dot = text.rfind('.');
    if (dot == std::string::npos || dot == 0 || dot + 1 == text.size())
      throw KinematicsError(at(src, p), "expected \"instance.port\", got \"" + text + "\"");
    PortRef r;
    r.instance = a.find_instance(text.substr(0, dot));
    r.port = text.substr(dot + 1);
    if (r.instance < 0) throw KinematicsError(at(src, p), "no module instance \"" + text.substr(0, dot) + "\"");
    const auto& inst = a.instances_[static_cast<std::size_t>(r.instance)];
    if (!inst.spec->find_port(r.port))
      throw KinematicsError(at(src, p), "module \"" + inst.module + "\" (instance \"" + inst.name + "\") has no port \"" + r.port + "\"");
    return r;
  };

  // Couplings first: they license the direct joint-to-joint joins of a drive on a slide.
  if (auto* cs = optional_member(doc, "couplings")) {
    if (!cs->is_array()) throw KinematicsError(at(src, "/couplings"), "expected an array");
    for (std::size_t k = 0; k < cs->size(); ++k) {
      auto p = child("/couplings", k);
      const json& c = (*cs)[k];
      Coupling cp;
      auto joint_ref = [&](const char* key, int& inst, std::string& joint, bool want_actuated) {
        auto jp = child(p, key);
        std::string text = string(member(c, key, src, p), src, jp);
        auto dot = text.rfind('.');
        if (dot == std::string::npos) throw KinematicsError(at(src, jp), "expected \"instance.joint\"");
        inst = a.find_instance(text.substr(0, dot));
        joint = text.substr(dot + 1);
        if (inst < 0) throw KinematicsError(at(src, jp), "no module instance \"" + text.substr(0, dot) + "\"");
        const auto& spec = *a.instances_[static_cast<std::size_t>(inst)].spec;
        const JointSpec* js = nullptr;
        for (const auto& j : spec.joints)
          if (j.name == joint) js = &j;
        if (!js) throw KinematicsError(at(src, jp), "module \"" + spec.name + "\" has no joint \"" + joint + "\"");
        if (js->actuated != want_actuated)
          throw KinematicsError(at(src, jp), want_actuated ? "the driver must be an actuated joint" : "the driven joint must be passive");
      };
      joint_ref("driver", cp.driver_instance, cp.driver_joint, true);
      joint_ref("driven", cp.driven_instance, cp.driven_joint, false);
      cp.ratio = number(member(c, "ratio", src, p), src, child(p, "ratio"));
      if (cp.ratio == 0.0) throw KinematicsError(at(src, child(p, "ratio")), "ratio must not be zero");
      a.couplings_.push_back(cp);
    }
  }

  std::set<std::pair<int, std::string>> used;
  UnionFind uf(a.instances_.size());
  const json& conns = member(doc, "connections", src, "");
  if (!conns.is_array()) throw KinematicsError(at(src, "/connections"), "expected an array");
  for (std::size_t k = 0; k < conns.size(); ++k) {
    auto p = child("/connections", k);
    const json& c = conns[k];
    Connection cn;
    cn.from = port_ref(member(c, "from", src, p), child(p, "from"));
    cn.to = port_ref(member(c, "to", src, p), child(p, "to"));
    if (auto* ang = optional_member(c, "angle")) cn.angle = number(*ang, src, child(p, "angle"));
    if (cn.from.instance == cn.to.instance) throw KinematicsError(at(src, p), "a module cannot be joined to itself");
    for (const auto* r : {&cn.from, &cn.to}) {
      if (!used.insert({r->instance, r->port}).second)
        throw KinematicsError(at(src, child(p, r == &cn.from ? "from" : "to")),
                              "port \"" + a.instances_[static_cast<std::size_t>(r->instance)].name + "." + r->port + "\" is already joined");
    }
    const auto& fa = *a.instances_[static_cast<std::size_t>(cn.from.instance)].spec;
    const auto& tb = *a.instances_[static_cast<std::size_t>(cn.to.instance)].spec;
    if (is_joint_module(fa) && is_joint_module(tb)) {
      bool coupled = false;
      for (const auto& cp : a.couplings_)
        if ((cp.driver_instance == cn.from.instance && cp.driven_instance == cn.to.instance) ||
            (cp.driver_instance == cn.to.instance && cp.driven_instance == cn.from.instance))
          coupled = true;
      if (!coupled)
        throw KinematicsError(at(src, p), "joint modules \"" + a.instances_[static_cast<std::size_t>(cn.from.instance)].name + "\" and \"" +
                                              a.instances_[static_cast<std::size_t>(cn.to.instance)].name +
                                              "\" are joined directly; put a link or connector between them");
    }
    if (!uf.unite(cn.from.instance, cn.to.instance) && !a.parallel_)
      throw KinematicsError(at(src, p), "this connection closes a loop; declare \"parallel\": true for a closed-chain robot");
    a.connections_.push_back(cn);
  }

  for (std::size_t i = 0; i < a.instances_.size(); ++i)
    if (uf.find(static_cast<int>(i)) != uf.find(a.root_))
      throw KinematicsError(at(src, child("/modules", a.instances_[i].name)), "module instance is not connected to the root \"" + root + "\"");

  if (auto* t = optional_member(doc, "tool")) {
    ToolMount tm;
    tm.at = port_ref(member(*t, "at", src, "/tool"), "/tool/at");
    tm.offset = pose(*t, src, "/tool");
    if (used.count({tm.at.instance, tm.at.port})) throw KinematicsError(at(src, "/tool/at"), "the tool port is joined to another module");
    a.tool_ = tm;
  }
  if (a.parallel_) a.trace_branches(doc);
  return a;
}

void AssemblyIncidenceMatrix::trace_branches(const json& doc) {
  const std::string& src = source_;
  auto name_of = [&](int i) { return instances_[static_cast<std::size_t>(i)].name; };
  if (auto* pl = optional_member(doc, "platform")) {
    std::string n = string(*pl, src, "/platform");
    platform_ = find_instance(n);
    if (platform_ < 0) throw KinematicsError(at(src, "/platform"), "no module instance \"" + n + "\"");
  } else if (tool_) {
    platform_ = tool_->at.instance;
  } else {
    throw KinematicsError(at(src, ""), "a closed-chain assembly names its \"platform\" (or mounts its tool on it)");
  }
  if (platform_ == root_) throw KinematicsError(at(src, "/platform"), "the platform cannot be the root");
  if (auto* h = optional_member(doc, "home")) home_ = pose(*h, src, "/home");

  // Connections of every instance: (connection index, own port, other instance, other port).
  struct End {
    int connection;
    std::string port;
    int other;
    std::string other_port;
  };
  std::vector<std::vector<End>> ends(instances_.size());
  for (std::size_t c = 0; c < connections_.size(); ++c) {
    const auto& cn = connections_[c];
    ends[static_cast<std::size_t>(cn.from.instance)].push_back({static_cast<int>(c), cn.from.port, cn.to.instance, cn.to.port});
    ends[static_cast<std::size_t>(cn.to.instance)].push_back({static_cast<int>(c), cn.to.port, cn.from.instance, cn.from.port});
  }
  std::vector<bool> on_branch(instances_.size(), false);
  on_branch[static_cast<std::size_t>(root_)] = on_branch[static_cast<std::size_t>(platform_)] = true;
  for (const End& start : ends[static_cast<std::size_t>(root_)]) {
    Branch b;
    b.base_port = start.port;
    int cur = start.other, conn = start.connection;
    std::string in = start.other_port;
    while (cur != platform_) {
      auto where = at(src, child("/connections", static_cast<std::size_t>(conn)));
      if (cur == root_ || on_branch[static_cast<std::size_t>(cur)])
        throw KinematicsError(where, "the branch from \"" + name_of(root_) + "." + b.base_port + "\" runs into \"" + name_of(cur) +
                                         "\" again; every loop closes through the platform \"" + name_of(platform_) + "\"");
      on_branch[static_cast<std::size_t>(cur)] = true;
      std::vector<const End*> onward;
      for (const End& e : ends[static_cast<std::size_t>(cur)])
        if (e.connection != conn) onward.push_back(&e);
      if (onward.empty())
        throw KinematicsError(where, "the branch from \"" + name_of(root_) + "." + b.base_port + "\" ends at \"" + name_of(cur) +
                                         "\" without reaching the platform \"" + name_of(platform_) + "\": the loop does not close");
      if (onward.size() > 1)
        throw KinematicsError(where, "the branch from \"" + name_of(root_) + "." + b.base_port + "\" splits at \"" + name_of(cur) +
                                         "\"; a closed-chain robot has unbranched legs from the base to the platform");
      b.steps.push_back({cur, in, onward[0]->port, conn});
      conn = onward[0]->connection;
      in = onward[0]->other_port;
      cur = onward[0]->other;
    }
    b.platform_port = in;
    b.last_connection = conn;
    if (b.steps.empty())
      throw KinematicsError(at(src, child("/connections", static_cast<std::size_t>(conn))), "the platform is joined to the root directly");
    branches_.push_back(std::move(b));
  }
  if (branches_.size() < 2)
    throw KinematicsError(at(src, "/connections"), "a closed-chain robot needs at least two branches from \"" + name_of(root_) +
                                                       "\" to the platform \"" + name_of(platform_) + "\", found " +
                                                       std::to_string(branches_.size()));
  // What is left hangs off the platform (tooling): it must be rigid.
  for (std::size_t i = 0; i < instances_.size(); ++i)
    if (!on_branch[i] && is_joint_module(*instances_[i].spec))
      throw KinematicsError(at(src, child("/modules", instances_[i].name)),
                            "module with joints hangs off the platform outside every branch; a loop through it does not close");
}

AssemblyIncidenceMatrix AssemblyIncidenceMatrix::load_file(const std::filesystem::path& path, const ModuleCatalog* catalog) {
  json doc = read_file(path.string());
  std::shared_ptr<const ModuleCatalog> owned;
  if (!catalog) {
    const json& c = member(doc, "catalog", path.string(), "");
    std::filesystem::path cpath = string(c, path.string(), "/catalog");
    if (cpath.is_relative()) cpath = path.parent_path() / cpath;
    try {
      owned = std::make_shared<const ModuleCatalog>(ModuleCatalog::load_file(cpath));
    } catch (const KinematicsError& e) {
      throw KinematicsError(at(path.string(), "/catalog"), std::string("cannot load catalog: ") + e.what());
    }
    catalog = owned.get();
  }
  AssemblyIncidenceMatrix a = from_json(doc, *catalog, path.string());
  a.owned_catalog_ = std::move(owned);
  return a;
}

Eigen::MatrixXi AssemblyIncidenceMatrix::incidence() const {
  Eigen::MatrixXi m = Eigen::MatrixXi::Zero(static_cast<Eigen::Index>(instances_.size()), static_cast<Eigen::Index>(connections_.size()));
  auto port_number = [&](const PortRef& r) {
    const auto& ports = instances_[static_cast<std::size_t>(r.instance)].spec->ports;
    for (std::size_t k = 0; k < ports.size(); ++k)
      if (ports[k].name == r.port) return static_cast<int>(k) + 1;
    return 0;
  };
  for (std::size_t c = 0; c < connections_.size(); ++c) {
    m(connections_[c].from.instance, static_cast<Eigen::Index>(c)) = port_number(connections_[c].from);
    m(connections_[c].to.instance, static_cast<Eigen::Index>(c)) = port_number(connections_[c].to);
  }
  return m;
}

}  // namespace cellvisor::kinematics
