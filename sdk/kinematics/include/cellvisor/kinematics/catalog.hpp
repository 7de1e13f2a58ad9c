// The module catalog: the static data of every module family (the paper's Table 4), loaded
// from JSON (cells/modules/catalog.json). All geometry is given in the module's own frame at
// joint position zero; see docs/kinematics.md for the file format.
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "cellvisor/kinematics/pose.hpp"

namespace cellvisor::kinematics {

enum class JointType { revolute, prismatic };

struct Geometry {
  enum class Shape { none, box, cylinder };
  Shape shape = Shape::none;
  Vector3 size = Vector3::Zero();  // box: x, y, z lengths; cylinder: radius, length, 0
  Pose origin;                     // in the body's module frame; a cylinder runs along z
};

// The inertial data of a rigid body, in the frame it is declared in.
struct Inertia {
  double mass = 0.0;
  Vector3 com = Vector3::Zero();
  Matrix3 about_com = Matrix3::Zero();  // tensor entries (Ixy = -∫xy dm), about the com
};

struct BodySpec {
  std::string name;
  Inertia inertia;
  Geometry geometry;
};

struct JointSpec {
  std::string name;
  JointType type = JointType::revolute;
  std::string parent_body;
  std::string child_body;
  Vector3 origin = Vector3::Zero();  // a point on the axis
  Vector3 axis = Vector3::UnitZ();   // unit
  double lower = 0.0;
  double upper = 0.0;
  double max_velocity = 0.0;  // rad/s or m/s, 0 = not given
  double max_effort = 0.0;    // N m or N, 0 = not given
  bool actuated = true;
};

// A connection flange. Its z axis points out of the module; two joined ports mate face to face
// (see AssemblyIncidenceMatrix for the exact relation).
struct PortSpec {
  std::string name;
  std::string body;
  Pose frame;
};

struct ModuleSpec {
  std::string name;
  std::string family;  // revolute_actuator, prismatic_actuator, wrist, passive_rotary, ...
  int series = 0;      // 70 or 90 (mm)
  std::vector<BodySpec> bodies;
  std::vector<JointSpec> joints;
  std::vector<PortSpec> ports;

  const PortSpec* find_port(const std::string& port) const;
  int body_index(const std::string& body) const;  // -1 when absent
  double mass() const;
};

class ModuleCatalog {
 public:
  static ModuleCatalog load_file(const std::filesystem::path& path);
  // `source` names the document in error messages.
  static ModuleCatalog from_json(const nlohmann::json& doc, const std::string& source);

  const ModuleSpec* find(const std::string& module) const;
  const std::map<std::string, ModuleSpec>& modules() const { return modules_; }
  const std::string& source() const { return source_; }

 private:
  std::map<std::string, ModuleSpec> modules_;
  std::string source_;
};

}  // namespace cellvisor::kinematics
