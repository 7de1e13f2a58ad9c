#pragma once

#include <filesystem>
#include <random>
#include <string>

#include "cellvisor/kinematics/assembly.hpp"
#include "cellvisor/kinematics/model.hpp"

namespace cellvisor::kinematics::test {

inline std::filesystem::path cells_dir() { return std::filesystem::path(CELLVISOR_SOURCE_DIR) / "cells"; }

inline RobotModel assembly_model(const std::string& name) {
  return generate_model(AssemblyIncidenceMatrix::load_file(cells_dir() / "assemblies" / (name + ".json")));
}

inline JointVector random_q(const RobotModel& m, std::mt19937_64& rng, double margin = 0.0) {
  JointVector q(m.dof());
  for (int i = 0; i < m.dof(); ++i) {
    std::uniform_real_distribution<double> d(m.joint(i).lower + margin, m.joint(i).upper - margin);
    q[i] = d(rng);
  }
  return q;
}

inline JointVector random_vec(int n, std::mt19937_64& rng, double scale) {
  std::uniform_real_distribution<double> d(-scale, scale);
  JointVector v(n);
  for (int i = 0; i < n; ++i) v[i] = d(rng);
  return v;
}

}  // namespace cellvisor::kinematics::test
