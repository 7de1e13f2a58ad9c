// Calibration on simulated data: errors of about 1 mm and 0.5 degree in every initial pose,
// 50 measured tool positions with 0.02 mm noise; after identification the position error on
// fresh poses is near the noise level.
#include "cellvisor/kinematics/calibration.hpp"

#include <gtest/gtest.h>

#include "cellvisor/kinematics/error.hpp"
#include "cellvisor/kinematics/kinematics.hpp"
#include "test_support.hpp"

using namespace cellvisor::kinematics;
using namespace cellvisor::kinematics::test;

namespace {

std::vector<Vector6> random_errors(int n, std::mt19937_64& rng, double rot, double trans) {
  std::normal_distribution<double> g(0.0, 1.0);
  std::vector<Vector6> e(static_cast<std::size_t>(n));
  for (auto& v : e) {
    for (int k = 0; k < 3; ++k) v[k] = rot * g(rng);
    for (int k = 3; k < 6; ++k) v[k] = trans * g(rng);
  }
  return e;
}

std::vector<CalibrationMeasurement> measure(const RobotModel& real, int count, std::mt19937_64& rng,
                                            double noise) {
  std::normal_distribution<double> g(0.0, noise);
  std::vector<CalibrationMeasurement> out;
  for (int k = 0; k < count; ++k) {
    CalibrationMeasurement m;
    m.q = random_q(real, rng, 0.1);
    m.tool = forward_kinematics(real, m.q);
    m.tool.p += Vector3(g(rng), g(rng), g(rng));
    out.push_back(m);
  }
  return out;
}

class Calibration : public ::testing::TestWithParam<std::string> {};

TEST_P(Calibration, RecoversThePositionAccuracyToTheNoiseLevel) {
  RobotModel nominal = assembly_model(GetParam());
  std::mt19937_64 rng(77);
  const double deg = 3.141592653589793 / 180;
  // Per axis 0.58 mm and 0.29 degree: about 1 mm and 0.5 degree per joint in all.
  RobotModel real = apply_origin_errors(
      nominal,
      random_errors(nominal.dof(), rng, 0.5 * deg / std::sqrt(3.0), 1e-3 / std::sqrt(3.0)));
  auto data = measure(real, 50, rng, 0.02e-3 / std::sqrt(3.0));
  auto fresh = measure(real, 200, rng, 0.0);

  CalibrationResult r = calibrate(nominal, data);
  double before = rms_position_error(nominal, fresh),
         after = rms_position_error(r.corrected, fresh);
  std::printf(
      "[ CALIB    ] %s: rms %.4f mm -> %.4f mm on fresh poses (fit %.4f -> %.4f mm, rank %d, %d "
      "iterations)\n",
      GetParam().c_str(), before * 1e3, after * 1e3, r.rms_before * 1e3, r.rms_after * 1e3, r.rank,
      r.iterations);
  EXPECT_GT(before, 1e-3);    // the perturbed robot is visibly off
  EXPECT_LT(after, 0.05e-3);  // near the 0.02 mm noise
  EXPECT_LT(r.rms_after, 0.03e-3);
  EXPECT_NEAR(r.rms_before, rms_position_error(nominal, data), 1e-15);
  ASSERT_EQ(r.parameters.size(), static_cast<std::size_t>(nominal.dof()));
  // The corrected model is the nominal one with the identified errors applied.
  RobotModel again = apply_origin_errors(nominal, r.parameters, r.tool_parameters);
  EXPECT_NEAR(rms_position_error(again, fresh), after, 1e-9);
  EXPECT_LT(r.rank, 6 * nominal.dof());  // positions alone cannot see every parameter
}

// A tool mounted 1 mm off its nominal centre point, on a robot whose encoders are off by
// 0.2 degree (the usual pair after a tool change): the offset turns with the last joint, so only
// the tool's own parameters can take it; with them the fresh-pose error falls to the noise.
TEST_P(Calibration, ToolCentrePointOffsetAndJointOffsetsAreIdentified) {
  RobotModel nominal = assembly_model(GetParam());
  std::mt19937_64 rng(2718);
  std::normal_distribution<double> g(0.0, 1.0);
  const double deg = 3.141592653589793 / 180;
  std::vector<Vector6> joint_offsets(static_cast<std::size_t>(nominal.dof()), Vector6::Zero());
  for (int i = 0; i < nominal.dof(); ++i)
    joint_offsets[static_cast<std::size_t>(i)].head<3>() =
        nominal.joint(i).axis * (0.2 * deg * g(rng));
  Vector6 tcp = Vector6::Zero();
  tcp.tail<3>() = Vector3(0.6, -0.48, 0.64) * 1e-3;  // 1 mm
  ASSERT_NEAR(tcp.tail<3>().norm(), 1e-3, 1e-12);
  RobotModel real = apply_origin_errors(nominal, joint_offsets, tcp);
  auto data = measure(real, 50, rng, 0.02e-3 / std::sqrt(3.0));
  auto fresh = measure(real, 200, rng, 0.0);

  CalibrationResult full = calibrate(nominal, data);
  CalibrationOptions no_tool;
  no_tool.tool = false;
  CalibrationResult joints_only = calibrate(nominal, data, no_tool);
  double before = rms_position_error(nominal, fresh);
  double after = rms_position_error(full.corrected, fresh),
         without = rms_position_error(joints_only.corrected, fresh);
  std::printf(
      "[ CALIB    ] %s, 1 mm TCP offset: rms %.4f mm -> %.4f mm with the tool's parameters, %.4f "
      "mm without\n",
      GetParam().c_str(), before * 1e3, after * 1e3, without * 1e3);
  EXPECT_GT(before, 1e-3);
  EXPECT_LT(after, 0.05e-3);      // well under 0.1 mm
  EXPECT_GT(without, 4 * after);  // the joints' parameters alone cannot absorb the offset
  // The tool's parameters took part (their split with the last joint's along its axis is free).
  EXPECT_GT(full.tool_parameters.tail<3>().norm(), 0.1e-3);
  EXPECT_EQ(joints_only.tool_parameters, Vector6::Zero());
}

INSTANTIATE_TEST_SUITE_P(Models, Calibration, ::testing::Values("serial7", "arm6"));

TEST(Calibration, FullPosesIdentifyMoreAndTooFewMeasurementsAreRefused) {
  RobotModel nominal = assembly_model("arm6");
  std::mt19937_64 rng(3);
  RobotModel real = apply_origin_errors(nominal, random_errors(6, rng, 0.005, 1e-3));
  auto data = measure(real, 40, rng, 0.0);
  CalibrationOptions o;
  o.positions_only = false;
  CalibrationResult r = calibrate(nominal, data, o);
  EXPECT_LT(r.rms_after, 1e-9);
  // With orientations measured, the tool's rotation is identified as well.
  Vector6 tool_error;
  tool_error << 0.004, -0.003, 0.002, 0.5e-3, -0.8e-3, 0.3e-3;
  RobotModel real_tool =
      apply_origin_errors(real, std::vector<Vector6>(6, Vector6::Zero()), tool_error);
  auto pose_data = measure(real_tool, 40, rng, 0.0);
  CalibrationResult t = calibrate(nominal, pose_data, o);
  EXPECT_LT(t.rms_after, 1e-9);
  for (const auto& d : measure(real_tool, 20, rng, 0.0)) {
    Pose got = forward_kinematics(t.corrected, d.q);
    EXPECT_LT((got.p - d.tool.p).norm(), 1e-8);
    EXPECT_LT(log_so3(got.R.transpose() * d.tool.R).norm(), 1e-8);
  }
  CalibrationResult p = calibrate(nominal, data);
  EXPECT_GT(r.rank, p.rank);
  data.resize(2);
  EXPECT_THROW(calibrate(nominal, data), KinematicsError);
}

}  // namespace
