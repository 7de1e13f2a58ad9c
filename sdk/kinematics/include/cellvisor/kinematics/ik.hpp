// Inverse kinematics: a robust numerical solver for any number of joints, and closed-form
// solutions (Paden-Kahan subproblems) for structures that allow them.
#pragma once

#include <array>
#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "cellvisor/kinematics/model.hpp"

namespace cellvisor::kinematics {

struct IkOptions {
  enum class Pick { first_found, nearest_to_seed };
  double position_tolerance = 1e-6;             // m
  double orientation_tolerance = 1e-6;          // rad
  int max_iterations = 80;                      // per attempt
  int max_attempts = 200;                       // the seed first, then random restarts
  std::chrono::microseconds time_budget{5000};  // CPU time of the calling thread
  Pick pick = Pick::first_found;
  int max_solutions = 8;  // nearest_to_seed stops after this many distinct solutions
  // The restarts of one solve are drawn from a generator seeded by this, the target and the
  // seed vector: a solve is a pure function of its arguments and the options (only a
  // time_budget that runs out can cut it short differently).
  std::uint64_t random_seed = 0x5eed;
  bool use_closed_form = true;  // when the structure allows it
};

struct IkResult {
  bool converged = false;
  JointVector q;                   // best found (within limits), the seed if nothing better
  double position_error = 0.0;     // m
  double orientation_error = 0.0;  // rad
  int iterations = 0;              // over all attempts
  int attempts = 0;
  bool closed_form = false;
};

// Errors between two poses: |p - p_target| and the rotation angle of R^T R_target.
double position_error(const Pose& a, const Pose& b);
double orientation_error(const Pose& a, const Pose& b);

class ClosedFormIk;

// The solutions of one closed-form solve, on the stack (an elbow arm with a spherical wrist has
// at most 8).
struct ClosedFormSolutions {
  std::array<JointVector, 8> q;
  int count = 0;
};

// Keeps a reference to the model: the model must outlive the solver. solve() and refine() keep
// no state between calls, so one solver may serve several threads at once (as long as nobody
// changes its options meanwhile).
class IkSolver {
 public:
  explicit IkSolver(const RobotModel& model, IkOptions options = {});
  ~IkSolver();
  IkSolver(IkSolver&&) noexcept;
  IkSolver& operator=(IkSolver&&) noexcept;

  IkResult solve(const Pose& target, const JointVector& seed) const;
  // One damped Newton attempt from `seed`, no restarts (trajectory tracking).
  IkResult refine(const Pose& target, const JointVector& seed, int max_iterations) const;

  const RobotModel& model() const { return *model_; }
  IkOptions& options() { return options_; }
  const IkOptions& options() const { return options_; }
  bool has_closed_form() const { return closed_form_ != nullptr; }

 private:
  bool attempt(const Pose& target, JointVector& q, int max_iterations, int& iterations,
               double& pos_err, double& rot_err) const;
  JointVector random_configuration(std::uint64_t& rng_state) const;

  const RobotModel* model_;
  IkOptions options_;
  std::unique_ptr<ClosedFormIk> closed_form_;
};

// Closed-form IK for a 6-joint serial revolute arm whose last three axes meet in a point (a
// spherical wrist) and whose first two axes meet; built only when the model has that shape.
class ClosedFormIk {
 public:
  // nullptr when the structure does not allow closed-form solutions; `why` says what is missing.
  static std::unique_ptr<ClosedFormIk> detect(const RobotModel& model, std::string* why = nullptr);
  // All solutions within the joint limits (revolute angles shifted by 2 pi into the limits when
  // possible), each checked to reach the target within `tolerance` by the product of
  // exponentials it was solved from (the forward kinematics, to rounding).
  std::vector<JointVector> solve(const Pose& target, double tolerance = 1e-9) const;
  // The same without allocating.
  void solve(const Pose& target, ClosedFormSolutions& out, double tolerance = 1e-9) const;
  // The solution nearest `seed` (Euclidean in the joints), checked the same way; false if there
  // is none. The same answer as the nearest of solve()'s, found by a branch-and-bound over the
  // elbow, shoulder and wrist branches, nearest branch first: along a path, where the seed is
  // the last sample's solution, the other branches are cut off before they are computed and
  // one solution is checked instead of eight.
  bool solve_near(const Pose& target, const JointVector& seed, JointVector& q,
                  double tolerance = 1e-9) const;

  ClosedFormIk(const RobotModel& model);

 private:
  struct Search;
  void search(Search& s) const;

  const RobotModel* model_;
  std::array<Vector3, 6> axis_;   // space-frame joint axes at q = 0 (unit)
  std::array<Vector3, 6> point_;  // a point on each axis
  std::array<RevoluteScrew, 6> screw_;  // each joint's, in the space frame at q = 0
  Pose home_, home_inverse_;     // T_{0,tool}(0) and its inverse
  Vector3 shoulder_;             // intersection of axes 1 and 2
  Vector3 wrist_;                // intersection of axes 4, 5, 6
};

}  // namespace cellvisor::kinematics
