#include "cellvisor/kinematics/calibration.hpp"

#include <Eigen/SVD>
#include <cmath>

#include "cellvisor/kinematics/error.hpp"
#include "cellvisor/kinematics/ik.hpp"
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

// F_i = T_{0,parent} T_{parent,i}(0): where joint i's error d_i acts, before the joint moves
// (`frames` from forward kinematics at the reading).
Pose error_frame(const RobotModel& model, const LinkFrames& frames, int i) {
  const Joint& j = model.joint(i);
  return (j.parent < 0 ? Pose{} : frames[j.parent]) * j.origin;
}

// Refuses joint readings of another length than the model's joints.
void check_reading(const ParallelModel& model, const JointVector& q, const std::string& what) {
  if (q.size() != model.joint_count())
    throw KinematicsError(what, "has " + std::to_string(q.size()) + " joint readings, the model " +
                                    std::to_string(model.joint_count()));
}

// The least-squares step for A step = r, damped on the SVD: sigma / (sigma^2 + lambda^2) instead
// of 1 / sigma. A direction the data barely sees (the last joint's own rotation while the tool
// point is nearly on its axis) would otherwise take a step of noise over a tiny sigma, far
// outside the linearisation; damped, it moves only as far as the data carries it. Directions
// below the threshold are left alone; `rank` counts the others.
Eigen::VectorXd damped_step(const Eigen::MatrixXd& A, const Eigen::VectorXd& r,
                            const CalibrationOptions& options, int& rank) {
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(A, Eigen::ComputeThinU | Eigen::ComputeThinV);
  svd.setThreshold(options.singular_threshold);
  const Eigen::VectorXd& sv = svd.singularValues();
  const double lambda = options.damping * (sv.size() ? sv[0] : 0.0);
  Eigen::VectorXd ur = svd.matrixU().transpose() * r;
  for (Eigen::Index k = 0; k < sv.size(); ++k)
    ur[k] = sv[k] > options.singular_threshold * sv[0]
                ? ur[k] * sv[k] / (sv[k] * sv[k] + lambda * lambda)
                : 0.0;
  rank = static_cast<int>(svd.rank());
  return svd.matrixV() * ur;
}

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
        const Pose F = error_frame(model, frames, i);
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
    Eigen::VectorXd step = damped_step(A, r, options, result.rank);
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

// ---------------------------------------------------------------------------------------------
// Self-calibration of closed chains from the loop-closure residue

ClosureResidue closure_residue(const ParallelModel& m, const std::vector<JointVector>& readings) {
  ClosureResidue out;
  std::size_t count = 0;
  double sum = 0, sum_angle = 0;
  for (const JointVector& q : readings) {
    Pose T0 = forward_kinematics(m.legs()[0].chain, m.leg_joints(q, 0));
    for (int k = 1; k < static_cast<int>(m.legs().size()); ++k) {
      Pose Tk = forward_kinematics(m.legs()[static_cast<std::size_t>(k)].chain, m.leg_joints(q, k));
      Vector3 dp = Tk.p - T0.p, dw = log_so3(Tk.R * T0.R.transpose());
      if (m.planar()) {  // what the plane of motion sees: in-plane offset, rotation about its normal
        Vector3 n = m.closure_rows().block<1, 3>(0, 0).transpose();
        dp -= n * n.dot(dp);
        dw = n * n.dot(dw);
      }
      double e = dp.norm(), a = dw.norm();
      sum += e * e;
      sum_angle += a * a;
      out.max = std::max(out.max, e);
      ++count;
    }
  }
  if (count) {
    out.rms = std::sqrt(sum / static_cast<double>(count));
    out.rms_angle = std::sqrt(sum_angle / static_cast<double>(count));
  }
  return out;
}

double rms_tool_error(const ParallelModel& m, const std::vector<ClosureToolMeasurement>& tool) {
  if (tool.empty()) return 0.0;
  double sum = 0;
  for (const auto& t : tool) {
    const Pose T0 = forward_kinematics(m.legs()[0].chain, m.leg_joints(t.q, 0));
    sum += ((T0 * m.tool()).p - t.tool).squaredNorm();
  }
  return std::sqrt(sum / static_cast<double>(tool.size()));
}

ClosureCalibrationResult calibrate_closure(const ParallelModel& nominal,
                                           const std::vector<JointVector>& readings,
                                           const CalibrationOptions& options) {
  return calibrate_closure(nominal, readings, {}, options);
}

ClosureCalibrationResult calibrate_closure(const ParallelModel& nominal,
                                           const std::vector<JointVector>& readings,
                                           const std::vector<ClosureToolMeasurement>& tool,
                                           const CalibrationOptions& options) {
  const auto& legs = nominal.legs();
  const int loops = static_cast<int>(legs.size()) - 1;
  if (loops < 1) throw KinematicsError(nominal.name(), "a closed chain needs two legs or more");
  for (std::size_t k = 0; k < readings.size(); ++k)
    check_reading(nominal, readings[k], "calibration reading " + std::to_string(k));
  for (std::size_t k = 0; k < tool.size(); ++k)
    check_reading(nominal, tool[k].q, "tool measurement " + std::to_string(k));
  // Columns: per leg, 6 per joint then 6 for its platform frame.
  std::vector<Eigen::Index> first(legs.size());
  Eigen::Index cols = 0;
  for (std::size_t l = 0; l < legs.size(); ++l) {
    first[l] = cols;
    cols += 6 * (legs[l].chain.dof() + 1);
  }
  const Eigen::MatrixXd& select = nominal.closure_rows();  // independent rows per loop
  const Eigen::Index rows_per = select.rows();
  const auto closure_rows = static_cast<Eigen::Index>(readings.size()) * rows_per;
  const auto rows = closure_rows + 3 * static_cast<Eigen::Index>(tool.size());
  if (rows < cols / 4)
    throw KinematicsError(nominal.name(), "too few readings (" + std::to_string(readings.size()) +
                                              ") for " + std::to_string(cols) + " parameters");

  ClosureCalibrationResult result{nominal, {}, {}, 0, 0, 0, 0, 0, 0, 0, 0};
  ClosureResidue before = closure_residue(nominal, readings);
  result.rms_before = before.rms;
  result.max_before = before.max;
  result.rms_angle_before = before.rms_angle;
  result.tool_rms_before = rms_tool_error(nominal, tool);
  std::vector<RobotModel> chains;
  for (const auto& leg : legs) chains.push_back(leg.chain);

  // The selected loop-closure residue of every reading (r = -residue) and, when A is given, its
  // Jacobian in the parameters.
  auto linearise = [&](const std::vector<RobotModel>& model, Eigen::VectorXd& r,
                       Eigen::MatrixXd* A) {
    Eigen::MatrixXd J(6 * loops, cols);
    Eigen::VectorXd e(6 * loops);
    for (std::size_t s = 0; s < readings.size(); ++s) {
      J.setZero();
      // Each leg's platform pose and the space twist every parameter moves it by: the error
      // d_i acts at F_i = T_{0,parent} T_{parent,i}(0), d_platform at the platform frame.
      std::vector<Pose> T(legs.size());
      for (std::size_t l = 0; l < legs.size(); ++l) {
        const RobotModel& chain = model[l];
        LinkFrames frames;
        T[l] = forward_kinematics(chain, nominal.leg_joints(readings[s], static_cast<int>(l)),
                                  frames);
        if (!A) continue;
        // Loop k: log(T_k T_0^-1) moves by dT_k d_k - dT_0 d_0 (space twists, near closure).
        for (int k = 1; k <= loops; ++k) {
          if (l != 0 && static_cast<int>(l) != k) continue;
          const double sign = l == 0 ? -1.0 : 1.0;
          auto block = [&](Eigen::Index c) { return J.block<6, 6>(6 * (k - 1), c); };
          for (int i = 0; i < chain.dof(); ++i)
            block(first[l] + 6 * i) += sign * error_frame(chain, frames, i).adjoint();
          block(first[l] + 6 * chain.dof()) += sign * T[l].adjoint();
        }
      }
      for (int k = 1; k <= loops; ++k)
        e.segment<6>(6 * (k - 1)) = log_se3(T[static_cast<std::size_t>(k)] * T[0].inverse());
      const auto row = static_cast<Eigen::Index>(s) * rows_per;
      if (A) A->middleRows(row, rows_per) = select * J;
      r.segment(row, rows_per) = -(select * e);
    }
    // Tool rows: the tool point through leg 0 against the measured one. A space twist (w; v) of
    // leg 0's platform moves the point p by v + w x p.
    const RobotModel& chain = model[0];
    for (std::size_t s = 0; s < tool.size(); ++s) {
      LinkFrames frames;
      const Pose T0 = forward_kinematics(chain, nominal.leg_joints(tool[s].q, 0), frames);
      const Vector3 p = (T0 * nominal.tool()).p;
      const auto row = closure_rows + 3 * static_cast<Eigen::Index>(s);
      r.segment<3>(row) = tool[s].tool - p;
      if (!A) continue;
      Eigen::Matrix<double, 3, 6> point;
      point << -skew(p), Matrix3::Identity();
      A->middleRows(row, 3).setZero();
      for (int i = 0; i < chain.dof(); ++i)
        A->block<3, 6>(row, first[0] + 6 * i) = point * error_frame(chain, frames, i).adjoint();
      A->block<3, 6>(row, first[0] + 6 * chain.dof()) = point * T0.adjoint();
    }
  };
  auto stepped = [&](const std::vector<RobotModel>& model, const Eigen::VectorXd& step) {
    std::vector<RobotModel> out = model;
    for (std::size_t l = 0; l < legs.size(); ++l) {
      RobotModel& chain = out[l];
      for (int i = 0; i < chain.dof(); ++i)
        chain.set_origin(i, chain.joint(i).origin *
                                exp_se3(Vector6(step.segment<6>(first[l] + 6 * i))));
      chain.set_tool(chain.tool() *
                     exp_se3(Vector6(step.segment<6>(first[l] + 6 * chain.dof()))));
    }
    return out;
  };

  // A planar robot's loop-closure rows see in-plane errors only (a rotation about each joint's
  // axis, a shift across it); a tilt out of the plane would move the platform in the plane
  // through its height without showing in them, so its parameters are kept in the plane.
  Eigen::MatrixXd basis;
  if (nominal.planar()) {
    basis = Eigen::MatrixXd::Zero(cols, cols / 2);
    for (std::size_t l = 0; l < legs.size(); ++l) {
      const RobotModel& chain = legs[l].chain;
      for (int i = 0; i <= chain.dof(); ++i) {
        Vector3 a = i < chain.dof() ? chain.joint(i).axis
                                    : Vector3(chain.tool().R.transpose() *
                                              chain.joint(chain.dof() - 1).axis);
        Vector3 u = a.unitOrthogonal(), w = a.cross(u);
        const Eigen::Index row = first[l] + 6 * i, col = row / 2;
        basis.block<3, 1>(row, col) = a;
        basis.block<3, 1>(row + 3, col + 1) = u;
        basis.block<3, 1>(row + 3, col + 2) = w;
      }
    }
  }

  // Levenberg-Marquardt on the damped SVD step: a step that does not lower the cost is refused
  // and the damping raised, so the identification never walks away from the data. Closure
  // cannot see every error (all the platform frames moved together, a frame slid along its own
  // joint's axis, ...); a weak prior on the parameters, 1e-3 of the data's largest singular
  // value, holds those at nominal, where otherwise noise would carry them far off while the
  // loops still close.
  const Eigen::Index free_cols = basis.size() ? basis.cols() : cols;
  Eigen::MatrixXd A(rows, cols), M(rows + free_cols, free_cols);
  Eigen::VectorXd r(rows), trial_r(rows), rhs(rows + free_cols);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(free_cols);  // the parameters, in the free basis
  CalibrationOptions damped = options;
  double prior = -1;
  for (int iter = 0; iter < options.max_iterations; ++iter) {
    linearise(chains, r, &A);
    M.topRows(rows) = basis.size() ? Eigen::MatrixXd(A * basis) : A;
    if (prior < 0) {
      Eigen::JacobiSVD<Eigen::MatrixXd> svd(M.topRows(rows));
      prior = 1e-3 * (svd.singularValues().size() ? svd.singularValues()[0] : 1.0);
    }
    M.bottomRows(free_cols) = prior * Eigen::MatrixXd::Identity(free_cols, free_cols);
    rhs.head(rows) = r;
    rhs.tail(free_cols) = -prior * x;
    const double cost = rhs.squaredNorm();
    bool accepted = false;
    Eigen::VectorXd step;
    for (int attempt = 0; attempt < 12 && !accepted; ++attempt) {
      step = damped_step(M, rhs, damped, result.rank);
      std::vector<RobotModel> trial =
          stepped(chains, basis.size() ? Eigen::VectorXd(basis * step) : step);
      linearise(trial, trial_r, nullptr);
      if (trial_r.squaredNorm() + prior * prior * (x + step).squaredNorm() < cost) {
        chains = std::move(trial);
        x += step;
        accepted = true;
        damped.damping = std::max(options.damping, damped.damping / 3);
      } else {
        damped.damping *= 10;
      }
    }
    result.iterations = iter + 1;
    if (!accepted || step.norm() < options.tolerance) break;
  }
  {  // the rank of what the loop closure itself identifies
    Eigen::JacobiSVD<Eigen::MatrixXd> svd(M.topRows(rows));
    svd.setThreshold(options.singular_threshold);
    result.rank = static_cast<int>(svd.rank());
  }

  for (std::size_t l = 0; l < legs.size(); ++l) {
    std::vector<Vector6> d;
    for (int i = 0; i < chains[l].dof(); ++i)
      d.push_back(log_se3(legs[l].chain.joint(i).origin.inverse() * chains[l].joint(i).origin));
    result.parameters.push_back(std::move(d));
    result.platform_parameters.push_back(log_se3(legs[l].chain.tool().inverse() * chains[l].tool()));
  }
  result.corrected = nominal.with_leg_chains(std::move(chains));
  ClosureResidue after = closure_residue(result.corrected, readings);
  result.rms_after = after.rms;
  result.max_after = after.max;
  result.rms_angle_after = after.rms_angle;
  result.tool_rms_after = rms_tool_error(result.corrected, tool);
  return result;
}

}  // namespace cellvisor::kinematics
