// Calibration on simulated data: errors of about 1 mm and 0.5 degree in every initial pose,
// 50 measured tool positions with 0.02 mm noise; after identification the position error on
// fresh poses is near the noise level.
#include <gtest/gtest.h>

#include "cellvisor/kinematics/calibration.hpp"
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

std::vector<CalibrationMeasurement> measure(const RobotModel& real, int count, std::mt19937_64& rng, double noise) {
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
  RobotModel real = apply_origin_errors(nominal, random_errors(nominal.dof(), rng, 0.5 * deg / std::sqrt(3.0), 1e-3 / std::sqrt(3.0)));
  auto data = measure(real, 50, rng, 0.02e-3 / std::sqrt(3.0));
  auto fresh = measure(real, 200, rng, 0.0);

  CalibrationResult r = calibrate(nominal, data);
  double before = rms_position_error(nominal, fresh), after = rms_position_error(r.corrected, fresh);
  std::printf("[ CALIB    ] %s: rms %.4f mm -> %.4f mm on fresh poses (fit %.4f -> %.4f mm, rank %d, %d iterations)\n",
              GetParam().c_str(), before * 1e3, after * 1e3, r.rms_before * 1e3, r.rms_after * 1e3, r.rank, r.iterations);
  EXPECT_GT(before, 1e-3);      // the perturbed robot is visibly off
  EXPECT_LT(after, 0.05e-3);    // near the 0.02 mm noise
  EXPECT_LT(r.rms_after, 0.03e-3);
  EXPECT_NEAR(r.rms_before, rms_position_error(nominal, data), 1e-15);
  ASSERT_EQ(r.parameters.size(), static_cast<std::size_t>(nominal.dof()));
  // The corrected model is the nominal one with the identified errors applied.
  RobotModel again = apply_origin_errors(nominal, r.parameters);
  EXPECT_NEAR(rms_position_error(again, fresh), after, 1e-9);
  EXPECT_LT(r.rank, 6 * nominal.dof());  // positions alone cannot see every parameter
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
  CalibrationResult p = calibrate(nominal, data);
  EXPECT_GT(r.rank, p.rank);
  data.resize(2);
  EXPECT_THROW(calibrate(nominal, data), KinematicsError);
}

}  // namespace
