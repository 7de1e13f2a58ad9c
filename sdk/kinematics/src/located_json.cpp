#include "cellvisor/kinematics/located_json.hpp"

#include <Eigen/Eigenvalues>
#include <cellvisor/files.hpp>
#include <cellvisor/json_pointer.hpp>
#include <cmath>

namespace cellvisor::kinematics::located {

std::string at(const std::string& source, const std::string& pointer) {
  return source + "#" + (pointer.empty() ? std::string("/") : pointer);
}

std::string child(const std::string& pointer, const std::string& key) {
  return pointer + "/" + json_pointer_token(key);
}

std::string child(const std::string& pointer, std::size_t index) {
  return pointer + "/" + std::to_string(index);
}

void require_object(const json& j, const std::string& source, const std::string& pointer) {
  if (!j.is_object()) throw KinematicsError(at(source, pointer), "expected an object");
}

const json& member(const json& obj, const std::string& key, const std::string& source,
                   const std::string& pointer) {
  require_object(obj, source, pointer);
  auto it = obj.find(key);
  if (it == obj.end()) throw KinematicsError(at(source, pointer), "missing \"" + key + "\"");
  return *it;
}

const json* optional_member(const json& obj, const std::string& key) {
  if (!obj.is_object()) return nullptr;
  auto it = obj.find(key);
  return it == obj.end() ? nullptr : &*it;
}

double number(const json& j, const std::string& source, const std::string& pointer) {
  if (!j.is_number()) throw KinematicsError(at(source, pointer), "expected a number");
  double v = j.get<double>();
  if (!std::isfinite(v)) throw KinematicsError(at(source, pointer), "not a finite number");
  return v;
}

std::string string(const json& j, const std::string& source, const std::string& pointer) {
  if (!j.is_string()) throw KinematicsError(at(source, pointer), "expected a string");
  return j.get<std::string>();
}

Vector3 vec3(const json& j, const std::string& source, const std::string& pointer) {
  if (!j.is_array() || j.size() != 3)
    throw KinematicsError(at(source, pointer), "expected an array of 3 numbers");
  return {number(j[0], source, child(pointer, 0)), number(j[1], source, child(pointer, 1)),
          number(j[2], source, child(pointer, 2))};
}

Vector3 unit_vec3(const json& j, const std::string& source, const std::string& pointer) {
  Vector3 v = vec3(j, source, pointer);
  double n = v.norm();
  if (n < 1e-9) throw KinematicsError(at(source, pointer), "axis has zero length");
  if (std::abs(n - 1.0) > 1e-6)
    throw KinematicsError(at(source, pointer),
                          "axis is not a unit vector (norm " + std::to_string(n) + ")");
  return v / n;
}

Pose pose(const json& j, const std::string& source, const std::string& pointer) {
  require_object(j, source, pointer);
  Vector3 xyz = Vector3::Zero(), rpy = Vector3::Zero();
  if (auto* x = optional_member(j, "xyz")) xyz = vec3(*x, source, child(pointer, "xyz"));
  if (auto* r = optional_member(j, "rpy")) rpy = vec3(*r, source, child(pointer, "rpy"));
  return Pose::from_xyz_rpy(xyz, rpy);
}

Matrix3 inertia6(const json& j, const std::string& source, const std::string& pointer) {
  if (!j.is_array() || j.size() != 6)
    throw KinematicsError(at(source, pointer), "expected [ixx, iyy, izz, ixy, ixz, iyz]");
  double v[6];
  for (std::size_t k = 0; k < 6; ++k) v[k] = number(j[k], source, child(pointer, k));
  Matrix3 I;
  I << v[0], v[3], v[4], v[3], v[1], v[5], v[4], v[5], v[2];
  Eigen::SelfAdjointEigenSolver<Matrix3> es(I, Eigen::EigenvaluesOnly);
  double scale = std::max(1.0, I.diagonal().cwiseAbs().maxCoeff());
  if (es.eigenvalues().minCoeff() < -1e-12 * scale)
    throw KinematicsError(at(source, pointer), "inertia tensor is not positive semi-definite");
  Vector3 d = es.eigenvalues();
  if (d(0) + d(1) < d(2) - 1e-9 * scale || d(0) + d(2) < d(1) - 1e-9 * scale ||
      d(1) + d(2) < d(0) - 1e-9 * scale)
    throw KinematicsError(at(source, pointer), "inertia tensor violates the triangle inequality");
  return I;
}

std::pair<double, double> limits(const json& j, const std::string& source,
                                 const std::string& pointer) {
  if (!j.is_array() || j.size() != 2)
    throw KinematicsError(at(source, pointer), "expected [lower, upper]");
  double lo = number(j[0], source, child(pointer, 0)), hi = number(j[1], source, child(pointer, 1));
  if (!(lo < hi))
    throw KinematicsError(at(source, pointer), "lower limit must be below the upper limit");
  return {lo, hi};
}

json to_json(const Vector3& v) {
  return json::array({v.x(), v.y(), v.z()});
}

json pose_json(const Pose& p) {
  return json{{"xyz", to_json(p.p)}, {"rpy", to_json(p.rpy())}};
}

json inertia_json(const Matrix3& I) {
  return json::array({I(0, 0), I(1, 1), I(2, 2), I(0, 1), I(0, 2), I(1, 2)});
}

json read_file(const std::string& path) {
  std::string text;
  try {
    text = read_input_file(path);
  } catch (const InputFileError& e) {
    throw KinematicsError(path, e.reason());
  }
  if (json_nesting_depth(text) > kMaxJsonNesting) throw KinematicsError(path, too_deeply_nested());
  try {
    return json::parse(text);
  } catch (const json::exception& e) {
    // A syntax error, and just as well a number past what a double holds (1e400).
    throw KinematicsError(path, "invalid JSON: " + without_quoted_input(e.what()));
  }
}

}  // namespace cellvisor::kinematics::located
