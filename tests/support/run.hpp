// Runs a program to completion for a test and hands back its exit code and output; reads the
// files it wrote.
#pragma once

#include <sys/wait.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

namespace cellvisor::test {

struct RunResult {
  int exit_code = -1;
  std::string out;
  std::string err;
};

inline std::string read_file(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// A file of one JSON value per line (cellvisord --event-log), blank lines skipped.
inline std::vector<nlohmann::json> read_json_lines(const std::string& path) {
  std::vector<nlohmann::json> out;
  std::istringstream in(read_file(path));
  for (std::string line; std::getline(in, line);)
    if (!line.empty()) out.push_back(nlohmann::json::parse(line));
  return out;
}

// The data (hex) of the frames with identifier `id` in a candump log ("(t) can0 601#40...").
inline std::vector<std::string> frames_with_id(const std::string& log, unsigned id) {
  char prefix[8];
  std::snprintf(prefix, sizeof prefix, " %03X#", id);
  std::vector<std::string> out;
  std::istringstream in(read_file(log));
  for (std::string line; std::getline(in, line);) {
    const auto at = line.find(prefix);
    if (at != std::string::npos) out.push_back(line.substr(at + 5));
  }
  return out;
}

// command is passed to /bin/sh; stdout and stderr go to files beside `scratch`.
inline RunResult run(const std::string& command, const std::string& scratch) {
  const std::string out = scratch + ".out", err = scratch + ".err";
  const int status = std::system((command + " >" + out + " 2>" + err + " </dev/null").c_str());
  RunResult r;
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  r.out = read_file(out);
  r.err = read_file(err);
  return r;
}

}  // namespace cellvisor::test
