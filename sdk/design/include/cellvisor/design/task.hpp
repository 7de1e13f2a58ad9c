// A task for configuration optimisation (cells/tasks/*.json) and a module inventory
// (cells/inventories/*.json); see docs/design.md for both formats. Every load error names the
// file and the JSON pointer ("task.json#/poses/2/xyz: expected an array of 3 numbers").
#pragma once

#include <filesystem>
#include <map>
#include <memory>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "cellvisor/kinematics/catalog.hpp"
#include "cellvisor/kinematics/pose.hpp"

namespace cellvisor::design {

namespace kin = cellvisor::kinematics;

// A pose the tool must reach, in cell coordinates.
struct TaskPose {
  std::string name;
  kin::Pose pose;
  double position_tolerance = 1e-4;     // m
  double orientation_tolerance = 1e-3;  // rad
  bool position_only = false;           // any tool orientation will do
};

// An axis-aligned box in cell coordinates that no link may enter.
struct KeepOutBox {
  std::string name;
  kin::Vector3 min = kin::Vector3::Zero();
  kin::Vector3 max = kin::Vector3::Zero();
};

// Weights of the cost of a feasible assembly (docs/design.md, "Cost"). The actuator weight is
// the largest: fewest actuators first (Reduced-DOF), then mass, dexterity and torque margin.
struct Objective {
  double actuators = 1000.0;  // per actuated joint
  double mass = 1.0;          // per kg of modules
  double dexterity = 10.0;    // times 1 / (1 + 100 * smallest manipulability over the poses)
  double torque = 10.0;       // times the largest |tau| / rated effort over joints and poses
};

struct Task {
  std::string name;
  std::string source;
  std::vector<TaskPose> poses;  // the declared poses, then the samples along the paths
  int declared_poses = 0;
  kin::Pose base;  // the robot's mount in the cell
  // Where the base module may stand on the mount (mount coordinates): a grid over a box, or the
  // mount's origin alone.
  std::vector<kin::Vector3> base_offsets{kin::Vector3::Zero()};
  double payload_mass = 0.0;
  kin::Vector3 payload_com = kin::Vector3::Zero();  // in the tool frame
  kin::Wrench tool_wrench;  // on the tool, tool frame (as kin::inverse_dynamics)
  std::vector<KeepOutBox> keep_out;
  Objective objective;
  int ik_attempts = 6;  // per pose: the seed, then deterministic restarts

  static Task load_file(const std::filesystem::path& path);
  static Task from_json(const nlohmann::json& doc, const std::string& source);
};

enum class ModuleRole { base, joint, straight_link, bend_link, tool, unused };

// Which catalog modules are available and how many of each, and the composition rules of the
// search space built from them.
struct Inventory {
  std::string name;
  std::string source;
  std::filesystem::path catalog_path;  // as resolved from the file
  std::shared_ptr<const kin::ModuleCatalog> catalog;
  std::map<std::string, int> counts;  // module -> how many
  std::string base;                   // the root module
  struct Adapter {
    int from = 0, to = 0;
    std::string module;
  };
  std::vector<Adapter> adapters;  // inserted where the chain's series drops
  int min_joints = 1;
  int max_joints = 4;
  std::vector<double> angles{0.0, 1.5707963267948966, 3.141592653589793, -1.5707963267948966};
  int max_links = 3;  // between two joint modules: bend, straight link, bend

  static Inventory load_file(const std::filesystem::path& path);
  // The catalog is looked up relative to `base_dir` unless `catalog` is given.
  static Inventory from_json(const nlohmann::json& doc, const std::string& source,
                             const std::filesystem::path& base_dir,
                             std::shared_ptr<const kin::ModuleCatalog> catalog = nullptr);
  const kin::ModuleSpec& spec(const std::string& module) const;
  int available(const std::string& module) const;
};

// How a module can take part in a serial chain, from its family and port geometry.
ModuleRole role_of(const kin::ModuleSpec& spec);

// The task a device of a cell must do: every frame its instructions name, with the approach pose
// above it (the device's "approach_mm", 100 mm unless set) and, for "shift", the part one pitch
// along the device's shift direction. Tolerances are the modular_robot plugin's way of moving.
nlohmann::json task_from_cell(const std::filesystem::path& cell, const std::string& device);

}  // namespace cellvisor::design
