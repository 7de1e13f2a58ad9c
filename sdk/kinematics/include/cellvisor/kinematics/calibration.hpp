// Kinematic calibration with the Local POE error model: the initial poses are corrected as
//   T_{parent,i}(0) <- T_{parent,i}(0) * exp([d_i]),  d_i = (dw; dv) in frame i, 6 per joint,
// and the tool frame likewise, T_tool <- T_tool * exp([d_tool]) with d_tool in the tool frame
// (a tool-centre-point offset turns with the last joint, so no joint's parameters can stand in
// for it), identified by iterative linearised least squares from measured tool positions (or
// poses). From positions alone the tool's rotation is not observable and stays as it was.
#pragma once

#include <vector>

#include "cellvisor/kinematics/model.hpp"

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

}  // namespace cellvisor::kinematics
