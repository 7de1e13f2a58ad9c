// The Assembly Incidence Matrix (AIM): which module instances are joined at which ports.
// File format (cells/assemblies/*.json), in brief:
//   {"assembly": name, "catalog": "path relative to this file", "root": instance,
//    "base": {"xyz", "rpy"}, "modules": {instance: module type, ...},
//    "connections": [{"from": "inst.port", "to": "inst.port", "angle": rad}, ...],
//    "tool": {"at": "inst.port", "xyz", "rpy"}, "couplings": [...], "parallel": false}
// A closed-chain robot declares "parallel": true and may name its "platform" instance (default:
// the tool's instance) and a "home" tool pose {"xyz", "rpy"} it is assembled in; every port of
// the root then starts a branch (leg), a chain of modules that must end on the platform.
// Two joined ports mate face to face: the frame of the `to` port equals the frame of the
// `from` port turned by `angle` about its z axis and then by pi about its x axis.
#pragma once

#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json_fwd.hpp>

#include "cellvisor/kinematics/catalog.hpp"

namespace cellvisor::kinematics {

struct ModuleInstance {
  std::string name;
  std::string module;  // catalog key
  const ModuleSpec* spec = nullptr;
};

struct PortRef {
  int instance = -1;
  std::string port;
};

struct Connection {
  PortRef from;
  PortRef to;
  double angle = 0.0;
};

// A passive joint driven by an actuator joint through a transmission (the stage's slide):
// driven position = ratio * driver position. The driver's own joint then moves no body.
struct Coupling {
  int driver_instance = -1;
  std::string driver_joint;
  int driven_instance = -1;
  std::string driven_joint;
  double ratio = 1.0;
};

// One branch of a closed chain, from the root to the platform: the modules in order, each
// entered through `in_port` and left through `out_port`.
struct BranchStep {
  int instance = -1;
  std::string in_port;
  std::string out_port;
  int connection = -1;  // the connection entering the module
};
struct Branch {
  std::string base_port;      // the root's port the branch starts at
  std::vector<BranchStep> steps;
  std::string platform_port;  // the platform's port it ends at
  int last_connection = -1;   // the connection onto the platform
};

struct ToolMount {
  PortRef at;
  Pose offset;  // tool centre point relative to the port frame
};

class AssemblyIncidenceMatrix {
 public:
  // Loads the catalog named in the file (relative to it) unless `catalog` is given.
  static AssemblyIncidenceMatrix load_file(const std::filesystem::path& path,
                                           const ModuleCatalog* catalog = nullptr);
  // The catalog must outlive the assembly.
  static AssemblyIncidenceMatrix from_json(const nlohmann::json& doc, const ModuleCatalog& catalog,
                                           const std::string& source);

  const std::string& name() const { return name_; }
  const std::string& source() const { return source_; }
  const std::vector<ModuleInstance>& instances() const { return instances_; }
  const std::vector<Connection>& connections() const { return connections_; }
  const std::vector<Coupling>& couplings() const { return couplings_; }
  int root() const { return root_; }
  const Pose& base() const { return base_; }
  const std::optional<ToolMount>& tool() const { return tool_; }
  bool parallel() const { return parallel_; }
  // Closed chains only: the platform instance (-1 otherwise), the branches in the order of the
  // root's ports, and the declared home tool pose.
  int platform() const { return platform_; }
  const std::vector<Branch>& branches() const { return branches_; }
  const std::optional<Pose>& home() const { return home_; }
  const ModuleCatalog& catalog() const { return *catalog_; }
  int find_instance(const std::string& name) const;

  // The incidence matrix proper: rows are module instances, columns connections; entry
  // k > 0 means the instance takes part in the connection through its port number k
  // (1-based, in the order of the module's ports), 0 means it does not.
  Eigen::MatrixXi incidence() const;

 private:
  std::string name_;
  std::string source_;
  std::vector<ModuleInstance> instances_;
  std::vector<Connection> connections_;
  std::vector<Coupling> couplings_;
  int root_ = 0;
  Pose base_;
  std::optional<ToolMount> tool_;
  bool parallel_ = false;
  int platform_ = -1;
  std::vector<Branch> branches_;
  std::optional<Pose> home_;
  void trace_branches(const nlohmann::json& doc);
  const ModuleCatalog* catalog_ = nullptr;
  std::shared_ptr<const ModuleCatalog> owned_catalog_;
};

}  // namespace cellvisor::kinematics
