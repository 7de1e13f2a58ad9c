// Closed-chain (parallel) robots: legs from the base to a platform, each leg a serial Local POE
// chain whose tool frame is the platform frame reached through that leg. The loop-closure
// equations say that every leg reaches the same platform pose.
//
// Joint vector of a parallel robot ("all joints"): the joints of leg 0, then of leg 1, ..., in
// the order of each leg from the base; actuated() picks the actuated ones in that order.
// Targets and results are tool poses (the tool on the platform), as for serial robots.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "cellvisor/kinematics/assembly.hpp"
#include "cellvisor/kinematics/model.hpp"

namespace cellvisor::kinematics {

struct ParallelLeg {
  std::string name;            // "leg1": the name of the root port the leg starts at
  RobotModel chain;            // base -> platform frame through this leg; its visuals() are
                               // the bodies of the leg's modules, each on the link it moves with
  std::vector<bool> actuated;  // per joint of the chain
  int offset = 0;              // index of its first joint in the full joint vector
};

class ParallelModel {
 public:
  // Generates the model of a closed-chain assembly ("parallel": true); checks the mobility.
  static ParallelModel generate(const AssemblyIncidenceMatrix& assembly);
  static ParallelModel load_file(const std::filesystem::path& assembly_file);

  const std::string& name() const { return name_; }
  int dof() const { return static_cast<int>(actuated_.size()); }  // = mobility (Grübler)
  int joint_count() const { return joint_count_; }
  bool planar() const { return planar_; }
  const std::vector<ParallelLeg>& legs() const { return legs_; }
  const Pose& tool() const { return tool_; }  // tool in the platform frame
  const Pose& home() const { return home_; }  // a tool pose the robot is assembled in
  // Drawing data: the base module's bodies in the base frame, and the bodies of the platform and
  // the modules mounted on it in the platform frame (the legs' bodies are in each leg's chain).
  const std::vector<Visual>& base_visuals() const { return base_visuals_; }
  const std::vector<Visual>& platform_visuals() const { return platform_visuals_; }
  double characteristic_length() const { return length_; }
  // Index in the full joint vector of every actuated joint, in order.
  const std::vector<int>& actuated_indices() const { return actuated_; }
  std::string joint_name(int index) const;  // "leg1/j1" style: leg name / joint name

  JointVector actuated(const JointVector& all) const;
  JointVector leg_joints(const JointVector& all, int leg) const;
  // The tool pose through leg 0.
  Pose tool_pose(const JointVector& all) const;
  // Largest disagreement between the platform poses of the legs: max over legs of the position
  // error (m) and the orientation error (rad) against leg 0.
  double closure_error(const JointVector& all) const;

  // Row selection that keeps the independent loop-closure equations (identity for spatial
  // robots, the plane's three per loop for planar ones); used by the solvers.
  const Eigen::MatrixXd& closure_rows() const { return rows_; }

  // The same robot with other leg chains of the same joints (a calibrated model; tests perturb
  // one this way). Throws if a chain's joint count differs from its leg's.
  ParallelModel with_leg_chains(std::vector<RobotModel> chains) const;

 private:
  std::string name_;
  std::vector<ParallelLeg> legs_;
  std::vector<int> actuated_;
  int joint_count_ = 0;
  bool planar_ = false;
  Pose tool_;
  Pose home_;
  double length_ = 1.0;
  std::vector<Visual> base_visuals_, platform_visuals_;
  Eigen::MatrixXd rows_;
};

struct ParallelOptions {
  // Refuse poses whose singularity measure (see singularity_measure) exceeds this; 0 = no check.
  double max_condition = 0.0;
  // IK: refuse a solution whose joints differ from the seed's by more than this (rad or m), so a
  // path solved pose after pose cannot jump to another branch when its own branch ends; 0 = any.
  double max_joint_step = 0.0;
  double tolerance = 1e-9;  // loop closure and target match, m and rad
  int max_iterations = 30;  // forward kinematics
  double max_step = 0.3;    // rad or m per Newton step of forward kinematics
  // Forward kinematics moves the actuators from the seed's values in stages of at most this
  // (rad or m), closing the loops after each, so it follows the seed's assembly mode.
  double continuation_step = 0.05;
};

struct ParallelIkResult {
  bool ok = false;
  JointVector q;           // all joints
  int failed_leg = -1;     // the leg that cannot reach, -1 if none or not a leg's fault
  double condition = 0.0;  // when checked
  std::string reason;      // why not, in words
};

struct ParallelFkResult {
  bool converged = false;
  bool mode_changed = false;  // converged, but to another assembly mode than the seed's
  Pose tool;
  JointVector q;  // all joints
  int iterations = 0;
  double residual = 0.0;
  std::string reason;
};

// Inverse kinematics: every joint of every leg for a tool pose. Each leg is solved on its own:
// closed form for a 6-revolute leg ending in a spherical joint whose first two axes meet
// (Paden-Kahan subproblems 3, 2, 2, 1), closed form for a planar 3-revolute leg (subproblems
// 3, 1, 1), damped Newton for other legs. Of a leg's solutions the one nearest the seed's joints
// is taken, so a path solved pose after pose, each seeded by the last, keeps its branch.
class ParallelIk {
 public:
  explicit ParallelIk(const ParallelModel& model, ParallelOptions options = {});
  ~ParallelIk();
  ParallelIk(ParallelIk&&) noexcept;
  ParallelIk& operator=(ParallelIk&&) noexcept;

  ParallelIkResult solve(const Pose& tool, const JointVector& seed) const;
  // Without a seed: of each leg's solutions the one farthest inside its joint limits (the
  // configuration to start a path from, e.g. at home).
  ParallelIkResult solve_centred(const Pose& tool) const;
  const ParallelModel& model() const { return *model_; }
  ParallelOptions& options() { return options_; }

 private:
  struct LegSolver;
  bool solve_leg(int leg, const Pose& platform, const JointVector* seed, JointVector& q,
                 std::string* why) const;
  ParallelIkResult solve(const Pose& tool, const JointVector* seed) const;
  const ParallelModel* model_;
  ParallelOptions options_;
  std::vector<LegSolver> solvers_;
};

// Forward kinematics: the passive joints and the tool pose for the actuated joints, by Newton
// on the loop-closure equations starting from `seed` (all joints, e.g. the last solution), the
// actuators moved from the seed's values in stages (continuation). Reports non-convergence, and
// a change of assembly mode (the sign of the reduced loop-closure Jacobian's determinant flips
// between stages: a forward singularity was crossed).
ParallelFkResult forward_kinematics(const ParallelModel& model, const JointVector& actuated,
                                    const JointVector& seed, const ParallelOptions& options = {});

// Forward Jacobian (6 x dof): tool twist (w; v of the tool origin, base axes) per actuator
// velocity, at a configuration where the loops close. Inverse Jacobian (dof x 6): actuator
// velocities per tool twist (the pseudo-inverse on the platform's motion space).
Eigen::MatrixXd forward_jacobian(const ParallelModel& model, const JointVector& all);
Eigen::MatrixXd inverse_jacobian(const ParallelModel& model, const JointVector& all);

// Condition number of the forward Jacobian, its linear rows divided by the model's
// characteristic length (the mean platform radius), over its dof largest singular values:
// 1 is isotropic, large near a singularity, infinity at one (forward singularity: the passive
// joints are not determined; inverse singularity: a leg stretched or folded).
double singularity_measure(const ParallelModel& model, const JointVector& all);

// The first sample of a tool path that cannot be taken (IK fails, or the singularity measure
// exceeds options.max_condition), -1 if all can; `why` names the sample and the reason.
int check_path(const ParallelIk& ik, const std::vector<Pose>& path, const JointVector& seed,
               std::string* why = nullptr);

// Statics and dynamics of the closed chain, by the principle of virtual work. Every leg is an
// open chain carrying its own modules' masses (a body moves with the last joint before it on the
// leg); leg 0's last link also carries the platform and every module on it (spindle, tooling).
// The actuators' efforts are the open legs' joint torques mapped through joint_rates():
//   tau_act = G^T tau_open,  G = d(all joints)/d(actuated joints),
// which leaves the passive joints free of torque. Gravity is each leg chain's gravity(); the
// tool wrench is the wrench the environment exerts on the tool, in the tool frame about the tool
// origin (as for serial robots, dynamics.hpp). At a forward singularity G does not exist and
// these throw KinematicsError.
//
// Rates of all joints per actuator rate (joint_count x dof), where the loops close.
Eigen::MatrixXd joint_rates(const ParallelModel& model, const JointVector& all);
// All joints' velocities and accelerations for the actuators' velocities and accelerations, at a
// configuration where the loops close (the accelerations include the term of the changing
// rates, dG/dt qd).
struct JointMotion {
  JointVector qd, qdd;  // all joints
};
JointMotion joint_motion(const ParallelModel& model, const JointVector& all,
                         const JointVector& actuated_qd, const JointVector& actuated_qdd);
// Actuator efforts (N m or N, one per actuated joint) that hold the robot at rest at `all`
// against gravity and `tool_wrench`.
JointVector actuator_statics(const ParallelModel& model, const JointVector& all,
                             const Wrench& tool_wrench = {});
// Actuator efforts along a motion: inertia, Coriolis and centrifugal terms, gravity and the
// tool wrench.
JointVector actuator_inverse_dynamics(const ParallelModel& model, const JointVector& all,
                                      const JointVector& actuated_qd,
                                      const JointVector& actuated_qdd,
                                      const Wrench& tool_wrench = {});

// The reachable workspace at one tool orientation: the grid points (spacing `step`) connected to
// the home position that IK reaches from a neighbour's solution (so on the home branch), within
// the singularity bound if one is set. Planar robots are sampled in their plane (an area).
struct WorkspaceOptions {
  Vector3 rpy = Vector3::Zero();  // tool orientation (roll, pitch, yaw), base frame
  bool home_orientation = true;   // ignore rpy and keep the home orientation
  double step = 0.01;             // m
  double max_condition = 0.0;     // 0 = no bound
  std::size_t max_points = 2000000;
};
struct Workspace {
  std::vector<Vector3> points;  // tool positions
  int dimension = 3;            // 2 for a planar robot
  double measure = 0.0;         // volume (m^3), or area (m^2) when dimension is 2
};
Workspace reachable_workspace(const ParallelModel& model, const WorkspaceOptions& options = {});

}  // namespace cellvisor::kinematics
