#include "cellvisor/kinematics/calibration.hpp"

#include <Eigen/SVD>
#include <cmath>

#include "cellvisor/kinematics/error.hpp"
#include "cellvisor/kinematics/kinematics.hpp"
#include "joint_transform.hpp"

namespace cellvisor::kinematics {

RobotModel apply_origin_errors(const RobotModel& model, const std::vector<Vector6>& errors,
                               const Vector6& tool_error) {
  if (errors.size() != static_cast<std::size_t>(model.dof()))
    throw KinematicsError(model.name(), "need 6 error parameters for each of the " +
                                            std::to_string(model.dof()) + " joints");
  RobotModel out = model;
  for (int i = 0; i < model.dof(); ++i)
    out.set_origin(i, model.joint(i).origin * exp_se3(errors[static_cast<std::size_t>(i)]));
  if (!tool_error.isZero(0.0)) out.set_tool(model.tool() * exp_se3(tool_error));
  return out;
}

double rms_position_error(const RobotModel& model,
                          const std::vector<CalibrationMeasurement>& data) {
  if (data.empty()) return 0.0;
  double sum = 0;
  for (const auto& d : data) sum += (forward_kinematics(model, d.q).p - d.tool.p).squaredNorm();
  return std::sqrt(sum / static_cast<double>(data.size()));
}

namespace {

double max_position_error(const RobotModel& model,
                          const std::vector<CalibrationMeasurement>& data) {
  double m = 0;
  for (const auto& d : data) m = std::max(m, (forward_kinematics(model, d.q).p - d.tool.p).norm());
  return m;
}

}  // namespace

CalibrationResult calibrate(const RobotModel& nominal,
                            const std::vector<CalibrationMeasurement>& data,
                            const CalibrationOptions& options) {
  const int n = nominal.dof();
  const int rows_per = options.positions_only ? 3 : 6;
  const auto rows = static_cast<Eigen::Index>(data.size()) * rows_per;
  const Eigen::Index tool_col = 6 * n;
  const Eigen::Index cols = tool_col + (options.tool ? 6 : 0);
  for (std::size_t k = 0; k < data.size(); ++k)
    if (data[k].q.size() != n)
      throw KinematicsError("calibration measurement " + std::to_string(k),
                            "has " + std::to_string(data[k].q.size()) +
                                " joint readings, the model " + std::to_string(n));
  if (rows < cols / 4)
    throw KinematicsError(nominal.name(), "too few measurements (" + std::to_string(data.size()) +
                                              ") for " + std::to_string(cols) + " parameters");

  CalibrationResult result;
  result.corrected = nominal;
  result.rms_before = rms_position_error(nominal, data);
  result.max_before = max_position_error(nominal, data);
  RobotModel& model = result.corrected;

  Eigen::MatrixXd A(rows, cols);
  Eigen::VectorXd r(rows);
  for (int iter = 0; iter < options.max_iterations; ++iter) {
    A.setZero();
    for (std::size_t k = 0; k < data.size(); ++k) {
      const auto row = static_cast<Eigen::Index>(k) * rows_per;
      const JointVector& q = data[k].q;
      LinkFrames frames;
      Pose tool = forward_kinematics(model, q, frames);
      // The error d_i acts at F_i = T_{0,parent} T_{parent,i}(0), before the joint moves.
      for (int i = 0; i < n; ++i) {
        const Joint& j = model.joint(i);
        Pose F = (j.parent < 0 ? Pose{} : frames[j.parent]) * j.origin;
        bool moves_tool = false;
        for (int a = model.tool_parent(); a >= 0; a = model.joint(a).parent)
          moves_tool = moves_tool || a == i;
        if (!moves_tool) continue;
        const Eigen::Index c = 6 * i;
        Vector3 arm = tool.p - F.p;
        // dp = R_F dv + (R_F dw) x (p_tool - p_F)
        A.block<3, 3>(row, c) = -skew(arm) * F.R;
        A.block<3, 3>(row, c + 3) = F.R;
        if (!options.positions_only) A.block<3, 3>(row + 3, c) = F.R;
      }
      if (options.tool) {
        // The error acts at the tool frame itself: its rotation does not move the tool origin.
        A.block<3, 3>(row, tool_col + 3) = tool.R;
        if (!options.positions_only) A.block<3, 3>(row + 3, tool_col) = tool.R;
      }
      r.segment<3>(row) = data[k].tool.p - tool.p;
      if (!options.positions_only)
        r.segment<3>(row + 3) = log_so3(data[k].tool.R * tool.R.transpose());
    }
    Eigen::JacobiSVD<Eigen::MatrixXd> svd(A, Eigen::ComputeThinU | Eigen::ComputeThinV);
    svd.setThreshold(options.singular_threshold);
    // Damped least squares on the SVD: sigma / (sigma^2 + lambda^2) instead of 1 / sigma. A
    // direction the data barely sees (the last joint's own rotation while the tool point is
    // nearly on its axis) would otherwise take a step of noise over a tiny sigma, far outside
    // the linearisation; damped, it moves only as far as the data carries it.
    const Eigen::VectorXd& sv = svd.singularValues();
    const double lambda = options.damping * (sv.size() ? sv[0] : 0.0);
    Eigen::VectorXd ur = svd.matrixU().transpose() * r;
    for (Eigen::Index k = 0; k < sv.size(); ++k)
      ur[k] = sv[k] > options.singular_threshold * sv[0]
                  ? ur[k] * sv[k] / (sv[k] * sv[k] + lambda * lambda)
                  : 0.0;
    Eigen::VectorXd step = svd.matrixV() * ur;
    result.rank = static_cast<int>(svd.rank());
    for (int i = 0; i < n; ++i)
      model.set_origin(i, model.joint(i).origin * exp_se3(Vector6(step.segment<6>(6 * i))));
    if (options.tool) model.set_tool(model.tool() * exp_se3(Vector6(step.segment<6>(tool_col))));
    result.iterations = iter + 1;
    if (step.norm() < options.tolerance) break;
  }

  result.parameters.resize(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i)
    result.parameters[static_cast<std::size_t>(i)] =
        log_se3(nominal.joint(i).origin.inverse() * model.joint(i).origin);
  result.tool_parameters = log_se3(nominal.tool().inverse() * model.tool());
  result.rms_after = rms_position_error(model, data);
  result.max_after = max_position_error(model, data);
  return result;
}

}  // namespace cellvisor::kinematics
