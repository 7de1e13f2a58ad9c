#pragma once

#include <stdexcept>
#include <string>

namespace cellvisor::kinematics {

// Every load, check and generation failure: `where` names the file and JSON pointer (or the
// model and joint), `reason` says what is wrong; what() is "where: reason".
class KinematicsError : public std::runtime_error {
 public:
  KinematicsError(std::string where, std::string reason)
      : std::runtime_error(where.empty() ? reason : where + ": " + reason),
        where_(std::move(where)), reason_(std::move(reason)) {}
  const std::string& where() const noexcept { return where_; }
  const std::string& reason() const noexcept { return reason_; }

 private:
  std::string where_;
  std::string reason_;
};

}  // namespace cellvisor::kinematics
