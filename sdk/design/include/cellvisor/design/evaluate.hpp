// The evaluation of one candidate assembly against a task: model generation, IK reach of every
// task pose within its tolerance (seeded from the previous pose's solution), joint limits,
// manipulability, static joint torques (gravity, payload and tool wrench) against each joint's
// rated effort, mass, actuator count and keep-out boxes; a verdict with its reason and a scalar
// cost (docs/design.md, "Evaluation"). The per-pose loops allocate nothing: joint vectors,
// Jacobians and link frames are fixed-capacity types on the stack.
#pragma once

#include <string>
#include <vector>

#include "cellvisor/design/space.hpp"
#include "cellvisor/design/task.hpp"
#include "cellvisor/kinematics/assembly.hpp"
#include "cellvisor/kinematics/model.hpp"

namespace cellvisor::design {

struct PoseResult {
  bool reached = false;
  double position_error = 0.0;     // m
  double orientation_error = 0.0;  // rad (0 for a position-only pose)
  double manipulability = 0.0;     // sqrt(det(J^T J)) of the tool-point Jacobian (n <= 6)
  kin::JointVector q;
  std::string collision;  // the keep-out box a link enters, empty when none
};

struct JointLoad {
  std::string joint;
  double peak = 0.0;   // largest |tau| over the poses (N m or N)
  double rated = 0.0;  // the module's rated effort (0 = not given, not checked)
};

struct Evaluation {
  bool feasible = false;
  std::string reason;  // why not (or "feasible")
  double cost = 0.0;   // lower is better; infeasible designs cost >= kInfeasible
  int actuators = 0;
  double mass = 0.0;                // kg, every module but the base
  double min_manipulability = 0.0;  // over the reached poses
  double torque_ratio = 0.0;        // largest |tau| / rated over joints and poses
  int poses_reached = 0;
  std::vector<PoseResult> poses;  // one per task pose, up to the first that failed
  std::vector<JointLoad> loads;
  // The cost terms of a feasible design (actuators, mass, dexterity, torque).
  double term_actuators = 0, term_mass = 0, term_dexterity = 0, term_torque = 0;
};

inline constexpr double kInfeasible = 1e6;

class Evaluator {
 public:
  // Both must outlive the evaluator.
  Evaluator(const Task& task, const SearchSpace& space);

  // Thread-safe: evaluate() keeps no state between calls.
  Evaluation evaluate(const Design& design) const;
  // As evaluate(), but never throws: a design whose model cannot be built is infeasible, with
  // the reason, at ten times the infeasible cost.
  Evaluation evaluate_safely(const Design& design) const;
  Evaluation evaluate(const kin::AssemblyIncidenceMatrix& assembly) const;
  // A generated model with the rated effort of each joint (0 = not checked) and its mass.
  Evaluation evaluate(const kin::RobotModel& model, const std::vector<double>& rated,
                      double mass) const;

  // The smallest cost any design with these joints could have (branch and bound).
  double lower_bound(int joints, double mass) const;

  const Task& task() const { return *task_; }
  const SearchSpace& space() const { return *space_; }

 private:
  const Task* task_;
  const SearchSpace* space_;
  std::vector<kin::Pose> targets_;  // the task poses in the robot's base frame
};

}  // namespace cellvisor::design
