// A cellvisor-devhost process for a test, and the clean-up of what Fast DDS leaves in /dev/shm.
#pragma once

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

extern char** environ;

namespace cellvisor::test {

// Removes the shared-memory segments and port locks of Fast DDS participants that are gone (a
// process killed with SIGKILL leaves them); those of live participants stay. `fastdds shm clean`
// (Debian's fastdds-tools) does the work.
inline void clean_dds_shm() {
  if (std::system("command -v fastdds >/dev/null 2>&1") == 0)
    [[maybe_unused]] int rc = std::system("fastdds shm clean >/dev/null 2>&1");
}

// cellvisor-devhost with `args` (after the program), its stderr in `stderr_file`.
class DevHostProcess {
 public:
  DevHostProcess(std::filesystem::path program, std::vector<std::string> args,
                 std::filesystem::path stderr_file)
      : program_(std::move(program)), args_(std::move(args)), stderr_(std::move(stderr_file)) {
    start();
  }
  ~DevHostProcess() { stop(); }
  DevHostProcess(const DevHostProcess&) = delete;
  DevHostProcess& operator=(const DevHostProcess&) = delete;

  void start() {
    const std::size_t before = text().size();
    std::vector<std::string> all = {program_.string()};
    all.insert(all.end(), args_.begin(), args_.end());
    std::vector<char*> argv;
    for (auto& a : all) argv.push_back(a.data());
    argv.push_back(nullptr);
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 2, stderr_.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    const int rc = posix_spawn(&pid_, argv[0], &fa, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&fa);
    if (rc != 0) throw std::runtime_error("cannot start " + program_.string());
    // Serving once it says so (its participant exists; discovery follows).
    for (int i = 0; i < 2000; ++i) {
      if (text().find("serving on DDS domain", before) != std::string::npos) break;
      if (!running()) throw std::runtime_error("cellvisor-devhost exited:\n" + text());
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
  }
  // SIGKILL, as a crash or a pulled plug: nothing is cleaned up by the host.
  void kill() {
    if (pid_ <= 0) return;
    ::kill(pid_, SIGKILL);
    int status = 0;
    ::waitpid(pid_, &status, 0);
    pid_ = -1;
  }
  void stop() {
    if (pid_ <= 0) return;
    ::kill(pid_, SIGTERM);
    for (int i = 0; i < 1000 && running(); ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    kill();
  }
  bool running() {
    if (pid_ <= 0) return false;
    int status = 0;
    if (::waitpid(pid_, &status, WNOHANG) == pid_) {
      pid_ = -1;
      return false;
    }
    return true;
  }
  pid_t pid() const { return pid_; }
  std::string text() const {
    std::ifstream in(stderr_);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  }

 private:
  std::filesystem::path program_;
  std::vector<std::string> args_;
  std::filesystem::path stderr_;
  pid_t pid_ = -1;
};

// A host's log: for each instruction id, how many times it was started and how it ended.
struct HostLog {
  std::map<std::uint64_t, int> starts;
  std::map<std::uint64_t, nlohmann::json> ends;  // the last end line's outcome
  std::map<std::uint64_t, std::string> names;
};

inline HostLog read_host_log(const std::filesystem::path& file) {
  HostLog log;
  std::ifstream in(file);
  for (std::string line; std::getline(in, line);) {
    if (line.empty()) continue;
    const auto j = nlohmann::json::parse(line);
    const auto id = j.at("id").get<std::uint64_t>();
    if (j.at("event") == "start") {
      ++log.starts[id];
      log.names[id] = j.value("instruction", "");
    } else {
      log.ends[id] = j.at("outcome");
    }
  }
  return log;
}

}  // namespace cellvisor::test
