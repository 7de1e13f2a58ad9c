// cellvisord --describe-plugins: what each loaded device type accepts, in words.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

namespace cellvisor::server {

// `types` as PluginRegistry::describe_types() gives them: per type its settings (name, type,
// range or values, default, required, description) and its instructions.
std::string describe_types_text(const nlohmann::json& types);

}  // namespace cellvisor::server
