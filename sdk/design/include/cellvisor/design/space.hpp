// The search space: serial chains built from an inventory by composition rules.
//
// A design is base -> joint 1 -> connector -> joint 2 -> ... -> joint n -> tool. A connector
// between two joint modules is up to three links: an optional bend (an angular link) turned by
// one of the allowed port angles, an optional straight link, and an optional second bend turned
// by an allowed angle; at least one of them (joint modules never join directly). Where the
// module series drops (90 -> 70) the inventory's adapter is inserted; it never rises. The tool is
// the inventory's gripper of the last series.
//
// Symmetry pruning: a straight link is axisymmetric, so a turn entering it is carried by the
// next connection and only the second bend has an angle when a straight link precedes it;
// turning what follows a revolute joint about its axis only shifts the joint's zero, so the
// bend after a revolute joint is not turned; a bend alone is always written as the second one.
// Every design in the space is an ordinary AIM assembly (to_assembly()).
#pragma once

#include <array>
#include <cstdint>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "cellvisor/design/task.hpp"

namespace cellvisor::design {

inline constexpr int kMaxStages = 8;

// One joint and the connector after it (ignored after the last joint). -1 means "none".
struct Stage {
  std::int8_t joint = -1;     // index into SearchSpace::joints()
  std::int8_t bend_out = -1;  // angle index of the first bend
  std::int8_t straight = -1;  // index into SearchSpace::straights()
  std::int8_t bend_in = -1;   // angle index of the second bend
  bool operator==(const Stage&) const = default;
};

struct Design {
  std::array<Stage, kMaxStages> stages{};
  int joints = 0;
  int base = 0;  // index into SearchSpace::base_offsets()
  bool operator==(const Design&) const = default;
};

// Why a design cannot be built (empty when it can).
struct Composition {
  bool ok = true;
  std::string reason;
};

class SearchSpace {
 public:
  explicit SearchSpace(const Inventory& inventory);
  // With the task's base placements.
  SearchSpace(const Inventory& inventory, const Task& task) : SearchSpace(inventory) {
    set_base_offsets(task.base_offsets);
  }

  const Inventory& inventory() const { return *inventory_; }
  // Where the base module may stand relative to the robot's mount (the task's base search);
  // written into the assembly's "base". One offset, zero, unless set.
  void set_base_offsets(std::vector<kin::Vector3> offsets);
  const std::vector<kin::Vector3>& base_offsets() const { return base_offsets_; }
  const std::vector<std::string>& joints() const { return joints_; }
  const std::vector<std::string>& straights() const { return straights_; }
  int angles() const { return static_cast<int>(inventory_->angles.size()); }

  // The canonical form: symmetric genes reset, stages past the last joint cleared.
  Design canonical(Design d) const;
  // Series rules and inventory counts of the whole design.
  Composition check(const Design& d) const;
  // The same for the first `stages` stages with their connectors, without the tool.
  Composition check_prefix(const Design& d, int stages) const;
  // The designs with `n` joints that pass check(), in enumeration order, counted by walking them.
  std::uint64_t count(int n) const;
  std::uint64_t size() const;  // over min_joints..max_joints
  // Calls visit(design) for every valid design with n joints in a fixed order; visit returns
  // false to stop. `prune(prefix, stages_fixed)` may cut a subtree (branch and bound).
  template <class Visit, class Prune>
  bool enumerate(int n, Visit&& visit, Prune&& prune) const;

  // The module sequence (instance name, module, angle of the connection entering it).
  struct Part {
    std::string instance;
    std::string module;
    double angle = 0.0;
  };
  std::vector<Part> parts(const Design& d) const;  // empty when the design cannot be built
  double mass(const Design& d) const;              // every module but the base
  double prefix_mass(const Design& d,
                     int stages) const;  // the joints and connectors of the first stages
  double lightest_tool() const { return lightest_tool_; }
  // The AIM document of the design, its catalog named relative to `dir` (where it will be written).
  nlohmann::json to_assembly(const Design& d, const std::string& name,
                             const std::string& catalog_ref) const;
  std::string key(const Design& d) const;  // short text naming the design
  std::string describe(
      const Design& d) const;  // "revolute-90 | bend(90) cylindrical-90-300 bend(180) | ..."

  // Joint-stage options: the connector choices valid after joint option `j` (for the GA and the
  // local moves, which draw from them).
  int connector_options(int joint) const;
  void set_connector(Stage& s, int option) const;

 private:
  struct Connector {
    std::int8_t bend_out, straight, bend_in;
  };
  const Inventory* inventory_;
  std::vector<kin::Vector3> base_offsets_{kin::Vector3::Zero()};
  std::vector<std::string> joints_, straights_;
  std::vector<int> joint_series_, straight_series_;
  std::vector<bool> joint_revolute_;
  std::vector<Connector> connectors_all_, connectors_revolute_;
  double lightest_tool_ = 0.0;
  std::string bend_for(int series) const;
  std::string tool_for(int series) const;
  std::string adapter(int from, int to) const;
  // Appends the parts of the first `stages` stages (with the tool when `with_tool`); false with
  // the reason when a series rule or the inventory refuses them.
  bool build(const Design& d, int stages, bool with_tool, std::vector<Part>& out,
             std::string& why) const;
};

template <class Visit, class Prune>
bool SearchSpace::enumerate(int n, Visit&& visit, Prune&& prune) const {
  for (std::size_t b = 0; b < base_offsets_.size(); ++b) {
    Design d;
    d.joints = n;
    d.base = static_cast<int>(b);
    // An odometer over (joint, connector) per stage; the last stage has no connector.
    std::array<int, kMaxStages> joint{}, conn{};
    int s = 0;
    auto connectors_of = [&](int stage) {
      return stage == n - 1 ? 1 : connector_options(joint[stage]);
    };
    auto advance = [&](int stage) {
      if (++conn[stage] >= connectors_of(stage)) {
        conn[stage] = 0;
        ++joint[stage];
      }
    };
    while (s >= 0) {
      if (joint[s] >= static_cast<int>(joints_.size())) {
        if (--s >= 0) advance(s);
        continue;
      }
      Stage& st = d.stages[static_cast<std::size_t>(s)];
      st = Stage{};
      st.joint = static_cast<std::int8_t>(joint[s]);
      if (s < n - 1) set_connector(st, conn[s]);
      for (int k = s + 1; k < kMaxStages; ++k) d.stages[static_cast<std::size_t>(k)] = Stage{};
      if (check_prefix(d, s + 1).ok && !prune(d, s + 1)) {
        if (s == n - 1) {
          if (check(d).ok && !visit(d)) return false;
        } else {
          ++s;
          joint[s] = 0;
          conn[s] = 0;
          continue;
        }
      }
      advance(s);
    }
  }
  return true;
}

}  // namespace cellvisor::design
