// The KDL equivalent of a RobotModel, built as kdl_parser builds one from a URDF: one segment
// per joint, Segment(Joint(p0, R0 axis), T(0), inertia), plus a fixed tool segment.
#pragma once

#include <kdl/chain.hpp>
#include <kdl/tree.hpp>

#include "cellvisor/kinematics/model.hpp"

namespace cellvisor::kinematics::test {

inline KDL::Frame to_kdl(const Pose& p) {
  return KDL::Frame(KDL::Rotation(p.R(0, 0), p.R(0, 1), p.R(0, 2), p.R(1, 0), p.R(1, 1), p.R(1, 2), p.R(2, 0), p.R(2, 1), p.R(2, 2)),
                    KDL::Vector(p.p.x(), p.p.y(), p.p.z()));
}

inline KDL::Vector to_kdl(const Vector3& v) { return KDL::Vector(v.x(), v.y(), v.z()); }

inline KDL::Segment kdl_segment(const Joint& j) {
  KDL::Frame f = to_kdl(j.origin);
  KDL::Vector axis = f.M * to_kdl(j.axis);
  KDL::Joint joint(j.name, f.p, axis, j.type == JointType::revolute ? KDL::Joint::RotAxis : KDL::Joint::TransAxis);
  const Matrix3& I = j.link.about_com;
  KDL::RigidBodyInertia inertia(j.link.mass, to_kdl(j.link.com),
                                KDL::RotationalInertia(I(0, 0), I(1, 1), I(2, 2), I(0, 1), I(0, 2), I(1, 2)));
  return KDL::Segment(j.name + "_link", joint, f, inertia);
}

inline KDL::Chain kdl_chain(const RobotModel& m) {
  KDL::Chain chain;
  for (const auto& j : m.joints()) chain.addSegment(kdl_segment(j));
  chain.addSegment(KDL::Segment("tool", KDL::Joint(KDL::Joint::None), to_kdl(m.tool())));
  return chain;
}

inline KDL::Tree kdl_tree(const RobotModel& m) {
  KDL::Tree tree("base");
  for (const auto& j : m.joints())
    tree.addSegment(kdl_segment(j), j.parent < 0 ? std::string("base") : m.joint(j.parent).name + "_link");
  tree.addSegment(KDL::Segment("tool", KDL::Joint(KDL::Joint::None), to_kdl(m.tool())),
                  m.tool_parent() < 0 ? std::string("base") : m.joint(m.tool_parent()).name + "_link");
  return tree;
}

}  // namespace cellvisor::kinematics::test
