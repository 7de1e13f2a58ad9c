// The Local POE model of a serial or tree-shaped robot:
//   T_{parent(i),i}(q_i) = T_{parent(i),i}(0) * exp([s_i] q_i),
// with the twist s_i in frame i: revolute (axis; 0), prismatic (0; axis), the axis through the
// origin of frame i. Link i moves with joint i; its inertia is given in frame i. Joints are
// ordered parents first. JSON format (SI units, exact):
//   {"format": "cellvisor-model/1", "units": {"length": "m", "angle": "rad", "mass": "kg",
//    "time": "s"}, "name", "gravity": [gx,gy,gz], "joints": [{"name", "type":
//    "revolute"|"prismatic", "origin": {"xyz", "rpy"}, "axis", "limits": [lo,hi], "mass", "com",
//    "inertia": [ixx,iyy,izz,ixy,ixz,iyz]}, ...], "tool": {"xyz", "rpy"}}
// A joint whose parent is not the joint listed before it carries "parent": name (or null for
// the base); a tool not on the last joint carries "parent" likewise. "format" and "units" are
// optional on reading; when present they must be these (units may also be the string "SI"):
// any other value is refused with its JSON pointer, never read as if it were SI.
#pragma once

#include <filesystem>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "cellvisor/kinematics/catalog.hpp"
#include "cellvisor/kinematics/pose.hpp"

namespace cellvisor::kinematics {

class AssemblyIncidenceMatrix;

// The "format" value a model file carries; readers refuse any other.
inline constexpr const char* kModelFormat = "cellvisor-model/1";

struct Joint {
  std::string name;
  JointType type = JointType::revolute;
  int parent = -1;  // index of the parent joint, -1 = base
  Pose origin;      // T_{parent,i}(0)
  Vector3 axis = Vector3::UnitZ();
  double lower = 0.0;
  double upper = 0.0;
  Inertia link;  // of link i, in frame i

  Twist screw() const {  // s_i in frame i
    return type == JointType::revolute ? Twist{axis, Vector3::Zero()}
                                       : Twist{Vector3::Zero(), axis};
  }
  bool within_limits(double q, double tolerance = 0.0) const {
    return q >= lower - tolerance && q <= upper + tolerance;
  }
};

// Terms of T_{parent,i}(q) precomputed from the origin and axis, so the hot loops pay one
// sincos and two scaled matrix sums per joint: R(q) = R0 + sin q A + (1 - cos q) B, with
// A = R0 [axis] and B = R0 [axis]^2 (revolute); p(q) = p0 + q d with d = R0 axis (prismatic).
// For serial chains the joint frames are also re-expressed with the axis along z: with Q_i
// the rotation taking z onto axis i, T_{0,n}(q) = C_1 Z(q_1) C_2 Z(q_2) ... C_n Z(q_n) C_tool,
// C_i = Q_{i-1}^T T_{i-1,i}(0) Q_i, Z a rotation about (or translation along) z.
//
// Dynamics runs in these z-aligned frames too (the link's inertia re-expressed in them), and a
// serial chain is also kept in the axis-to-axis form of modified Denavit-Hartenberg: frame i''
// has z on axis i, its origin on the common normal to axis i+1 and x along that normal, so
// T_{(i-1)'',i''}(q) = Rx(alpha) Tx(a) Rz(theta + q) Tz(d) (revolute; Tz(d + q) prismatic):
// four scalar steps instead of a general pose product.
struct JointKernel {
  Matrix3 R0, A, B;
  Vector3 p0, d;
  bool revolute = true;
  Matrix3 Q;  // z -> axis
  Pose C;     // Q_{parent}^T T_{parent,i}(0) Q_i
  // Link i in frame i' = frame i * Q: mass, centre of mass, inertia about the centre of mass,
  // and the spatial inertia about the origin, rows and columns (w; v).
  double mass = 0.0;
  Vector3 com = Vector3::Zero();
  Matrix3 inertia = Matrix3::Zero();
  Matrix6 spatial_inertia = Matrix6::Zero();
  // Axis-to-axis step from frame (i-1)'' (unused for the first joint, see chain_start()).
  double cos_alpha = 1.0, sin_alpha = 0.0, a = 0.0, theta = 0.0, dh_d = 0.0, cos_theta = 1.0,
         sin_theta = 0.0;
};

// Drawing data kept from the assembly for URDF export (not part of the model JSON).
struct Visual {
  int link = -1;      // -1 = base
  Geometry geometry;  // origin in the link frame
};

class RobotModel {
 public:
  RobotModel() = default;
  RobotModel(std::string name, std::vector<Joint> joints, Pose tool,
             Vector3 gravity = Vector3(0, 0, -9.81), int tool_parent = -2);

  static RobotModel from_json(const nlohmann::json& doc, const std::string& source);
  static RobotModel load_file(const std::filesystem::path& path);
  nlohmann::json to_json() const;
  void save_file(const std::filesystem::path& path) const;

  const std::string& name() const { return name_; }
  int dof() const { return static_cast<int>(joints_.size()); }
  const std::vector<Joint>& joints() const { return joints_; }
  const Joint& joint(int i) const { return joints_[static_cast<std::size_t>(i)]; }
  int find_joint(const std::string& name) const;  // -1 when absent
  const Pose& tool() const { return tool_; }
  int tool_parent() const { return tool_parent_; }  // joint carrying the tool, -1 = base
  const Vector3& gravity() const { return gravity_; }
  void set_gravity(const Vector3& g) { gravity_ = g; }
  bool is_serial() const { return serial_; }

  JointVector lower_limits() const;
  JointVector upper_limits() const;
  // Index of the first joint outside its limits (by more than `tolerance`), -1 if none.
  int first_violation(const JointVector& q, double tolerance = 1e-9) const;

  // Replaces T_{parent,i}(0) (calibration writes the corrected model this way).
  void set_origin(int joint, const Pose& origin);
  void set_tool(const Pose& tool) {
    tool_ = tool;
    refresh();
  }

  const JointKernel& kernel(int i) const { return kernels_[static_cast<std::size_t>(i)]; }
  const Pose& tool_kernel() const { return tool_kernel_; }  // Q_{tool parent}^T T_tool
  // Serial chains: T_{0,1''}(0), and whether the axis-to-axis form holds (to 1e-12).
  bool has_axis_chain() const { return axis_chain_; }
  const Pose& chain_start() const { return chain_start_; }

  std::vector<Visual>& visuals() { return visuals_; }
  const std::vector<Visual>& visuals() const { return visuals_; }

 private:
  void check(const std::string& where) const;
  void refresh();

  std::string name_;
  std::vector<Joint> joints_;
  Pose tool_;
  int tool_parent_ = -1;
  Vector3 gravity_ = Vector3(0, 0, -9.81);
  bool serial_ = true;
  std::vector<Visual> visuals_;
  void refresh_axis_chain();

  std::vector<JointKernel> kernels_;
  Pose tool_kernel_;
  bool axis_chain_ = false;
  Pose chain_start_;
};

// Model generation from catalog + AIM (the assembly's base pose becomes part of the first
// joints' origins, so the model's base frame is the cell's robot-mount frame).
RobotModel generate_model(const AssemblyIncidenceMatrix& assembly);

// URDF text of the model (links link_0 = base ... , joints as in the model, a fixed tool joint).
std::string to_urdf(const RobotModel& model);

}  // namespace cellvisor::kinematics
