// Kinematic calibration with the Local POE error model: the initial poses are corrected as
//   T_{parent,i}(0) <- T_{parent,i}(0) * exp([d_i]),  d_i = (dw; dv) in frame i, 6 per joint,
// and the tool frame likewise, T_tool <- T_tool * exp([d_tool]) with d_tool in the tool frame
// (a tool-centre-point offset turns with the last joint, so no joint's parameters can stand in
// for it), identified by iterative linearised least squares from measured tool positions (or
// poses). From positions alone the tool's rotation is not observable and stays as it was.
#pragma once

#include <vector>

#include "cellvisor/kinematics/model.hpp"
#include "cellvisor/kinematics/parallel.hpp"

namespace cellvisor::kinematics {

struct CalibrationMeasurement {
  JointVector q;  // joint readings
  Pose tool;      // measured tool pose; only tool.p is used when positions_only
};

struct CalibrationOptions {
  bool positions_only = true;
  int max_iterations = 20;
  double tolerance = 1e-12;          // stop when the parameter step is smaller (norm)
  double singular_threshold = 1e-8;  // relative; directions the data cannot see are left alone
  double damping = 1e-5;  // relative to the largest singular value (damped least squares)
  bool tool = true;       // identify the tool frame's six parameters too
};

struct CalibrationResult {
  RobotModel corrected;
  std::vector<Vector6> parameters;            // d_i per joint
  Vector6 tool_parameters = Vector6::Zero();  // d_tool (zero when options.tool is false)
  double rms_before = 0.0;                    // m (position residual over the measurements)
  double rms_after = 0.0;
  double max_before = 0.0;
  double max_after = 0.0;
  int iterations = 0;
  int rank = 0;  // identifiable combinations
};

CalibrationResult calibrate(const RobotModel& nominal,
                            const std::vector<CalibrationMeasurement>& data,
                            const CalibrationOptions& options = {});

// Applies the error parameters to a model (the corrected model; also how tests perturb one).
RobotModel apply_origin_errors(const RobotModel& model, const std::vector<Vector6>& errors,
                               const Vector6& tool_error = Vector6::Zero());

// RMS of |p_measured - p_model| over the measurements.
double rms_position_error(const RobotModel& model, const std::vector<CalibrationMeasurement>& data);

// Self-calibration of a closed-chain robot whose passive joints carry sensors: with every joint
// read, the legs of the nominal model disagree about where the platform is (the loop-closure
// residue), and the same error model per leg, d_i for every joint and d_platform for the leg's
// platform frame (its chain's tool), is identified to make them agree, by the same damped least
// squares. No external measurement is needed; what closure cannot see (moving every leg's
// platform frame together, the robot's placement in the cell) is left as it was.
struct ClosureCalibrationResult {
  ParallelModel corrected;
  std::vector<std::vector<Vector6>> parameters;  // per leg, d_i per joint
  std::vector<Vector6> platform_parameters;      // per leg, d_platform
  // Loop-closure residue over the readings: the distance between the platform origins the legs
  // reach (m) and the angle between their platform frames (rad), RMS and largest.
  double rms_before = 0.0, rms_after = 0.0, max_before = 0.0, max_after = 0.0;
  double rms_angle_before = 0.0, rms_angle_after = 0.0;
  // With tool measurements: |p_measured - p_model| over them (m), RMS before and after.
  double tool_rms_before = 0.0, tool_rms_after = 0.0;
  int iterations = 0;
  int rank = 0;
};

// `readings`: every joint (ParallelModel's order) at poses the robot was moved to.
ClosureCalibrationResult calibrate_closure(const ParallelModel& nominal,
                                           const std::vector<JointVector>& readings,
                                           const CalibrationOptions& options = {});

// A tool position measured from outside (a laser tracker, a touch probe on a reference) in the
// robot's base frame, with every joint read there.
struct ClosureToolMeasurement {
  JointVector q;  // every joint, ParallelModel's order
  Vector3 tool;   // the tool centre point, measured
};

// The same, with tool measurements added to the closure data: they pin what the loops cannot
// see (every platform frame moved together, which is where the tool sits on the platform; and,
// where the passive joints do not fix the platform, how the legs place it), so the tool comes
// where the actuators put it. Their rows are weighted as the closure's position rows (m).
ClosureCalibrationResult calibrate_closure(const ParallelModel& nominal,
                                           const std::vector<JointVector>& readings,
                                           const std::vector<ClosureToolMeasurement>& tool,
                                           const CalibrationOptions& options = {});

// RMS of |p_measured - p_model| over tool measurements, the tool placed through the first leg.
double rms_tool_error(const ParallelModel& model, const std::vector<ClosureToolMeasurement>& tool);

// RMS and largest loop-closure residue (m) and RMS angle (rad) of `model` over `readings`; for
// a planar robot, in its plane of motion (what its loop-closure equations constrain).
struct ClosureResidue {
  double rms = 0.0, max = 0.0, rms_angle = 0.0;
};
ClosureResidue closure_residue(const ParallelModel& model, const std::vector<JointVector>& readings);

}  // namespace cellvisor::kinematics
