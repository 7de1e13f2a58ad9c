#include <cstdio>
#include <cstdlib>
#include <sstream>

#include "cellvisor/kinematics/model.hpp"

namespace cellvisor::kinematics {

namespace {

std::string num(double v) {
  // Shortest text that reads back to the same double.
  char buf[32];
  for (int precision = 15; precision <= 17; ++precision) {
    std::snprintf(buf, sizeof buf, "%.*g", precision, v);
    if (std::strtod(buf, nullptr) == v) break;
  }
  return buf;
}

std::string vec(const Vector3& v) { return num(v.x()) + " " + num(v.y()) + " " + num(v.z()); }

std::string origin(const Pose& p) { return "<origin xyz=\"" + vec(p.p) + "\" rpy=\"" + vec(p.rpy()) + "\"/>"; }

std::string escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      default: out += c;
    }
  }
  return out;
}

}  // namespace

std::string to_urdf(const RobotModel& model) {
  std::ostringstream o;
  auto link_name = [&](int i) { return i < 0 ? std::string("base_link") : escape(model.joint(i).name) + "_link"; };
  auto visuals = [&](int link) {
    for (const auto& v : model.visuals()) {
      if (v.link != link) continue;
      o << "    <visual>" << origin(v.geometry.origin) << "<geometry>";
      if (v.geometry.shape == Geometry::Shape::box) o << "<box size=\"" << vec(v.geometry.size) << "\"/>";
      else o << "<cylinder radius=\"" << num(v.geometry.size.x()) << "\" length=\"" << num(v.geometry.size.y()) << "\"/>";
      o << "</geometry></visual>\n";
    }
  };
  o << "<?xml version=\"1.0\"?>\n<robot name=\"" << escape(model.name()) << "\">\n";
  o << "  <link name=\"base_link\">\n";
  visuals(-1);
  o << "  </link>\n";
  for (int i = 0; i < model.dof(); ++i) {
    const Joint& j = model.joint(i);
    const Matrix3& I = j.link.about_com;
    o << "  <link name=\"" << link_name(i) << "\">\n";
    if (j.link.mass > 0) {
      o << "    <inertial><origin xyz=\"" << vec(j.link.com) << "\" rpy=\"0 0 0\"/><mass value=\"" << num(j.link.mass)
        << "\"/><inertia ixx=\"" << num(I(0, 0)) << "\" ixy=\"" << num(I(0, 1)) << "\" ixz=\"" << num(I(0, 2))
        << "\" iyy=\"" << num(I(1, 1)) << "\" iyz=\"" << num(I(1, 2)) << "\" izz=\"" << num(I(2, 2)) << "\"/></inertial>\n";
    }
    visuals(i);
    o << "  </link>\n";
    o << "  <joint name=\"" << escape(j.name) << "\" type=\"" << (j.type == JointType::revolute ? "revolute" : "prismatic")
      << "\">\n    <parent link=\"" << link_name(j.parent) << "\"/><child link=\"" << link_name(i) << "\"/>\n    "
      << origin(j.origin) << "<axis xyz=\"" << vec(j.axis) << "\"/>\n    <limit lower=\"" << num(j.lower) << "\" upper=\""
      << num(j.upper) << "\" effort=\"0\" velocity=\"0\"/>\n  </joint>\n";
  }
  o << "  <link name=\"tool\"/>\n  <joint name=\"tool_mount\" type=\"fixed\">\n    <parent link=\""
    << link_name(model.tool_parent()) << "\"/><child link=\"tool\"/>\n    " << origin(model.tool()) << "\n  </joint>\n";
  o << "</robot>\n";
  return o.str();
}

}  // namespace cellvisor::kinematics
