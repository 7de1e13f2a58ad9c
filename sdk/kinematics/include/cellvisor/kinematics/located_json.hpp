// Located JSON reading: every value read from a file names its "file#/pointer" in the error it
// throws. Used by the catalog, assembly and model loaders and by the design files.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "cellvisor/kinematics/error.hpp"
#include "cellvisor/kinematics/pose.hpp"

namespace cellvisor::kinematics::located {

using nlohmann::json;

// "file#/pointer" as used in every message.
std::string at(const std::string& source, const std::string& pointer);
std::string child(const std::string& pointer, const std::string& key);
std::string child(const std::string& pointer, std::size_t index);

const json& member(const json& obj, const std::string& key, const std::string& source,
                   const std::string& pointer);
const json* optional_member(const json& obj, const std::string& key);
void require_object(const json& j, const std::string& source, const std::string& pointer);
double number(const json& j, const std::string& source, const std::string& pointer);
std::string string(const json& j, const std::string& source, const std::string& pointer);
Vector3 vec3(const json& j, const std::string& source, const std::string& pointer);
Vector3 unit_vec3(const json& j, const std::string& source, const std::string& pointer);
// {"xyz": [..], "rpy": [..]}, both optional (zero).
Pose pose(const json& j, const std::string& source, const std::string& pointer);
// [ixx, iyy, izz, ixy, ixz, iyz] -> symmetric tensor; checks it is positive semi-definite.
Matrix3 inertia6(const json& j, const std::string& source, const std::string& pointer);
std::pair<double, double> limits(const json& j, const std::string& source,
                                 const std::string& pointer);

json to_json(const Vector3& v);
json pose_json(const Pose& p);
json inertia_json(const Matrix3& I);
json read_file(const std::string& path);

}  // namespace cellvisor::kinematics::located
