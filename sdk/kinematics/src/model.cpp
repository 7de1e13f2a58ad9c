#include "cellvisor/kinematics/model.hpp"

#include <cmath>
#include <fstream>
#include <set>

#include "cellvisor/kinematics/located_json.hpp"

namespace cellvisor::kinematics {

using namespace located;

RobotModel::RobotModel(std::string name, std::vector<Joint> joints, Pose tool, Vector3 gravity,
                       int tool_parent)
    : name_(std::move(name)), joints_(std::move(joints)), tool_(tool), gravity_(gravity) {
  tool_parent_ = tool_parent == -2 ? dof() - 1 : tool_parent;
  for (int i = 0; i < dof(); ++i)
    if (joint(i).parent != i - 1) serial_ = false;
  if (tool_parent_ != dof() - 1) serial_ = false;
  check(name_);
  refresh();
}

void RobotModel::refresh() {
  kernels_.resize(joints_.size());
  for (std::size_t i = 0; i < joints_.size(); ++i) {
    const Joint& j = joints_[i];
    JointKernel& k = kernels_[i];
    Matrix3 K = skew(j.axis);
    k.R0 = j.origin.R;
    k.A = j.origin.R * K;
    k.B = j.origin.R * K * K;
    k.p0 = j.origin.p;
    k.d = j.origin.R * j.axis;
    k.revolute = j.type == JointType::revolute;
    Vector3 x = j.axis.unitOrthogonal();
    k.Q.col(0) = x;
    k.Q.col(1) = j.axis.cross(x);
    k.Q.col(2) = j.axis;
    Matrix3 Qp =
        j.parent < 0 ? Matrix3::Identity() : kernels_[static_cast<std::size_t>(j.parent)].Q;
    k.C = Pose{Qp.transpose(), Vector3::Zero()} * j.origin * Pose{k.Q, Vector3::Zero()};
    k.mass = j.link.mass;
    k.com = k.Q.transpose() * j.link.com;
    k.inertia = k.Q.transpose() * j.link.about_com * k.Q;
    // About the frame origin: [[Ic + m [c][c]^T, m [c]], [m [c]^T, m 1]].
    Matrix3 cx = skew(k.com);
    k.spatial_inertia.topLeftCorner<3, 3>() = k.inertia + k.mass * cx * cx.transpose();
    k.spatial_inertia.topRightCorner<3, 3>() = k.mass * cx;
    k.spatial_inertia.bottomLeftCorner<3, 3>() = k.mass * cx.transpose();
    k.spatial_inertia.bottomRightCorner<3, 3>() = k.mass * Matrix3::Identity();
  }
  Matrix3 Qt =
      tool_parent_ < 0 ? Matrix3::Identity() : kernels_[static_cast<std::size_t>(tool_parent_)].Q;
  tool_kernel_ = Pose{Qt.transpose(), Vector3::Zero()} * tool_;
  refresh_axis_chain();
}

void RobotModel::refresh_axis_chain() {
  axis_chain_ = false;
  const int n = dof();
  if (!serial_ || n == 0) return;
  // Frames i' at q = 0 in base coordinates.
  std::vector<Pose> F(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i)
    F[static_cast<std::size_t>(i)] = (i == 0 ? Pose{} : F[static_cast<std::size_t>(i - 1)]) *
                                     kernels_[static_cast<std::size_t>(i)].C;
  // Frames i'': z on axis i, origin at the foot of the common normal to axis i+1, x along it.
  std::vector<Pose> G(F);
  for (int i = 0; i + 1 < n; ++i) {
    const Vector3 o0 = F[static_cast<std::size_t>(i)].p,
                  z0 = F[static_cast<std::size_t>(i)].R.col(2);
    const Vector3 o1 = F[static_cast<std::size_t>(i + 1)].p,
                  z1 = F[static_cast<std::size_t>(i + 1)].R.col(2);
    const Vector3 d = o1 - o0;
    const Vector3 n01 = z0.cross(z1);
    Vector3 foot = o0, x;
    if (n01.norm() > 1e-9) {
      x = n01.normalized();
      foot = o0 + (d.cross(z1).dot(n01) / n01.squaredNorm()) * z0;
    } else {
      const Vector3 perp = d - z0 * z0.dot(d);
      x = perp.norm() > 1e-12 ? Vector3(perp.normalized())
                              : Vector3(F[static_cast<std::size_t>(i)].R.col(0));
    }
    Pose& g = G[static_cast<std::size_t>(i)];
    g.R.col(0) = x;
    g.R.col(1) = z0.cross(x);
    g.R.col(2) = z0;
    g.p = foot;
  }
  chain_start_ = G[0];
  for (int i = 1; i < n; ++i) {
    const Pose C = G[static_cast<std::size_t>(i - 1)].inverse() * G[static_cast<std::size_t>(i)];
    JointKernel& k = kernels_[static_cast<std::size_t>(i)];
    const double alpha = std::atan2(-C.R(1, 2), C.R(2, 2));
    k.cos_alpha = std::cos(alpha);
    k.sin_alpha = std::sin(alpha);
    k.theta = std::atan2(-C.R(0, 1), C.R(0, 0));
    k.cos_theta = std::cos(k.theta);
    k.sin_theta = std::sin(k.theta);
    k.a = C.p.x();
    k.dh_d = -k.sin_alpha * C.p.y() + k.cos_alpha * C.p.z();
    // The form holds by construction; check it, and keep the general chain where it does not.
    const Pose rebuilt = Pose{rotation_about(Vector3::UnitX(), alpha), Vector3::Zero()} *
                         Pose{Matrix3::Identity(), Vector3(k.a, 0, 0)} *
                         Pose{rotation_about(Vector3::UnitZ(), k.theta), Vector3::Zero()} *
                         Pose{Matrix3::Identity(), Vector3(0, 0, k.dh_d)};
    if ((rebuilt.R - C.R).cwiseAbs().maxCoeff() > 1e-12 ||
        (rebuilt.p - C.p).cwiseAbs().maxCoeff() > 1e-12 * std::max(1.0, C.p.norm()))
      return;
  }
  axis_chain_ = true;
}

void RobotModel::set_origin(int joint, const Pose& origin) {
  joints_[static_cast<std::size_t>(joint)].origin = origin;
  refresh();
}

void RobotModel::check(const std::string& where) const {
  if (joints_.size() > static_cast<std::size_t>(kMaxJoints))
    throw KinematicsError(where, "more than " + std::to_string(kMaxJoints) + " joints");
  std::set<std::string> names;
  for (int i = 0; i < dof(); ++i) {
    const Joint& j = joint(i);
    std::string w = where + ": joint " + std::to_string(i) + " \"" + j.name + "\"";
    if (!names.insert(j.name).second) throw KinematicsError(w, "duplicate joint name");
    if (j.parent >= i || j.parent < -1)
      throw KinematicsError(w, "parent must come before the joint");
    if (std::abs(j.axis.norm() - 1.0) > 1e-9) throw KinematicsError(w, "axis is not a unit vector");
    if (!(j.lower < j.upper)) throw KinematicsError(w, "lower limit must be below the upper limit");
    if (j.link.mass < 0) throw KinematicsError(w, "negative mass");
  }
  if (tool_parent_ < -1 || tool_parent_ >= dof())
    throw KinematicsError(where, "tool parent out of range");
}

int RobotModel::find_joint(const std::string& name) const {
  for (int i = 0; i < dof(); ++i)
    if (joint(i).name == name) return i;
  return -1;
}

JointVector RobotModel::lower_limits() const {
  JointVector v(dof());
  for (int i = 0; i < dof(); ++i) v[i] = joint(i).lower;
  return v;
}

JointVector RobotModel::upper_limits() const {
  JointVector v(dof());
  for (int i = 0; i < dof(); ++i) v[i] = joint(i).upper;
  return v;
}

int RobotModel::first_violation(const JointVector& q, double tolerance) const {
  for (int i = 0; i < dof(); ++i)
    if (!joint(i).within_limits(q[i], tolerance)) return i;
  return -1;
}

namespace {

// The units a model file may declare; the numbers are read as they stand, so only SI is
// accepted (a file in millimetres or degrees is refused rather than read as metres and radians).
struct UnitRule {
  const char* quantity;
  const char* unit;
};
constexpr UnitRule kUnits[] = {{"length", "m"}, {"angle", "rad"}, {"mass", "kg"}, {"time", "s"}};

void check_format(const json& doc, const std::string& src) {
  const json* f = optional_member(doc, "format");
  if (!f) return;
  std::string v = string(*f, src, "/format");
  if (v == kModelFormat) return;
  std::string why = "unsupported format \"" + v + "\"";
  if (v.rfind("cellvisor-model/", 0) == 0) why += " (a different version of the model format)";
  throw KinematicsError(at(src, "/format"),
                        why + "; this version reads \"" + std::string(kModelFormat) + "\"");
}

void check_units(const json& doc, const std::string& src) {
  const json* u = optional_member(doc, "units");
  if (!u) return;
  if (u->is_string()) {
    if (u->get<std::string>() == "SI") return;
    throw KinematicsError(at(src, "/units"),
                          "unsupported units \"" + u->get<std::string>() +
                              "\"; expected \"SI\" or an object such as {\"length\": \"m\"}");
  }
  if (!u->is_object())
    throw KinematicsError(at(src, "/units"), "expected \"SI\" or an object of units per quantity");
  for (auto it = u->begin(); it != u->end(); ++it) {
    const std::string p = child("/units", it.key());
    const UnitRule* rule = nullptr;
    for (const auto& r : kUnits)
      if (it.key() == r.quantity) rule = &r;
    if (!rule)
      throw KinematicsError(
          at(src, p), "unknown quantity \"" + it.key() + "\" (known: length, angle, mass, time)");
    std::string v = string(it.value(), src, p);
    if (v != rule->unit)
      throw KinematicsError(at(src, p), "unsupported " + it.key() + " unit \"" + v +
                                            "\"; model files are in SI (\"" + rule->unit + "\")");
  }
}

}  // namespace

RobotModel RobotModel::from_json(const json& doc, const std::string& src) {
  require_object(doc, src, "");
  check_format(doc, src);
  check_units(doc, src);
  std::string name = string(member(doc, "name", src, ""), src, "/name");
  Vector3 gravity(0, 0, -9.81);
  if (auto* g = optional_member(doc, "gravity")) gravity = vec3(*g, src, "/gravity");
  const json& js = member(doc, "joints", src, "");
  if (!js.is_array()) throw KinematicsError(at(src, "/joints"), "expected an array");
  if (js.size() > static_cast<std::size_t>(kMaxJoints))
    throw KinematicsError(at(src, "/joints"),
                          "more than " + std::to_string(kMaxJoints) + " joints");
  std::vector<Joint> joints;
  std::set<std::string> names;
  for (std::size_t k = 0; k < js.size(); ++k) {
    auto p = child("/joints", k);
    const json& j = js[k];
    Joint jt;
    jt.name = string(member(j, "name", src, p), src, child(p, "name"));
    if (!names.insert(jt.name).second)
      throw KinematicsError(at(src, child(p, "name")), "duplicate joint name \"" + jt.name + "\"");
    std::string type = string(member(j, "type", src, p), src, child(p, "type"));
    if (type == "revolute")
      jt.type = JointType::revolute;
    else if (type == "prismatic")
      jt.type = JointType::prismatic;
    else
      throw KinematicsError(at(src, child(p, "type")),
                            "joint type must be \"revolute\" or \"prismatic\"");
    jt.parent = static_cast<int>(k) - 1;
    if (auto* par = optional_member(j, "parent")) {
      if (par->is_null()) {
        jt.parent = -1;
      } else {
        std::string pn = string(*par, src, child(p, "parent"));
        jt.parent = -2;
        for (std::size_t m = 0; m < joints.size(); ++m)
          if (joints[m].name == pn) jt.parent = static_cast<int>(m);
        if (jt.parent == -2)
          throw KinematicsError(at(src, child(p, "parent")), "no earlier joint \"" + pn + "\"");
      }
    }
    jt.origin = pose(member(j, "origin", src, p), src, child(p, "origin"));
    jt.axis = unit_vec3(member(j, "axis", src, p), src, child(p, "axis"));
    std::tie(jt.lower, jt.upper) = limits(member(j, "limits", src, p), src, child(p, "limits"));
    jt.link.mass = number(member(j, "mass", src, p), src, child(p, "mass"));
    if (jt.link.mass < 0)
      throw KinematicsError(at(src, child(p, "mass")), "mass must not be negative");
    jt.link.com = vec3(member(j, "com", src, p), src, child(p, "com"));
    jt.link.about_com = inertia6(member(j, "inertia", src, p), src, child(p, "inertia"));
    joints.push_back(std::move(jt));
  }
  Pose tool;
  int tool_parent = static_cast<int>(joints.size()) - 1;
  if (auto* t = optional_member(doc, "tool")) {
    tool = pose(*t, src, "/tool");
    if (auto* par = optional_member(*t, "parent")) {
      if (par->is_null()) {
        tool_parent = -1;
      } else {
        std::string pn = string(*par, src, "/tool/parent");
        tool_parent = -2;
        for (std::size_t m = 0; m < joints.size(); ++m)
          if (joints[m].name == pn) tool_parent = static_cast<int>(m);
        if (tool_parent == -2)
          throw KinematicsError(at(src, "/tool/parent"), "no joint \"" + pn + "\"");
      }
    }
  }
  RobotModel model;
  model.name_ = std::move(name);
  model.joints_ = std::move(joints);
  model.tool_ = tool;
  model.tool_parent_ = tool_parent;
  model.gravity_ = gravity;
  model.serial_ = true;
  for (int i = 0; i < model.dof(); ++i)
    if (model.joint(i).parent != i - 1) model.serial_ = false;
  if (tool_parent != model.dof() - 1) model.serial_ = false;
  model.check(src);
  model.refresh();
  return model;
}

RobotModel RobotModel::load_file(const std::filesystem::path& path) {
  return from_json(read_file(path.string()), path.string());
}

json RobotModel::to_json() const {
  json joints = json::array();
  for (int i = 0; i < dof(); ++i) {
    const Joint& j = joint(i);
    json o = json::object();
    o["name"] = j.name;
    o["type"] = j.type == JointType::revolute ? "revolute" : "prismatic";
    if (j.parent != i - 1) o["parent"] = j.parent < 0 ? json(nullptr) : json(joint(j.parent).name);
    o["origin"] = pose_json(j.origin);
    o["axis"] = located::to_json(j.axis);
    o["limits"] = json::array({j.lower, j.upper});
    o["mass"] = j.link.mass;
    o["com"] = located::to_json(j.link.com);
    o["inertia"] = inertia_json(j.link.about_com);
    joints.push_back(std::move(o));
  }
  json tool = pose_json(tool_);
  if (tool_parent_ != dof() - 1)
    tool["parent"] = tool_parent_ < 0 ? json(nullptr) : json(joint(tool_parent_).name);
  json units = json::object();
  for (const auto& r : kUnits) units[r.quantity] = r.unit;
  return json{{"format", kModelFormat}, {"units", units},
              {"name", name_},          {"gravity", located::to_json(gravity_)},
              {"joints", joints},       {"tool", tool}};
}

void RobotModel::save_file(const std::filesystem::path& path) const {
  std::ofstream out(path);
  if (!out) throw KinematicsError(path.string(), "cannot write file");
  out << to_json().dump(2) << "\n";
  if (!out) throw KinematicsError(path.string(), "write failed");
}

}  // namespace cellvisor::kinematics
