// cell.reload as cellvisord does it: the cell file it was started with, read again with the
// same --param and --set values (the request's params on top), checked exactly as at start
// (schema and meaning, plugins, devices, bindings, net analysis, soundness), then put in place
// by Supervisor::reload. Reading the files and the analysis, which may take seconds, run on a
// thread of its own so the supervisor, its devices and the API keep being served meanwhile.
#pragma once

#include <atomic>
#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <cellvisor/server/cell.hpp>
#include <cellvisor/server/plugin_registry.hpp>
#include <cellvisor/server/supervisor.hpp>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <thread>
#include <vector>

#include "check.hpp"

namespace cellvisor::server {

struct ReloadSettings {
  std::filesystem::path file;  // the cell file cellvisord was started with
  ParameterOverrides params;   // --param
  CellPatches patches;         // --set
  CheckLimits limits;
  bool allow_unsound = false;
  // Scanned again before each reload, so a plugin installed meanwhile is found.
  std::vector<std::filesystem::path> plugin_directories;
};

class CellReloader {
 public:
  using Done = std::function<void(ReloadResult)>;

  CellReloader(boost::asio::io_context& io, Supervisor& sup, PluginRegistry& plugins,
               ReloadSettings settings);
  // Cuts a running analysis short and waits for its thread; its reload is dropped.
  ~CellReloader();
  CellReloader(const CellReloader&) = delete;
  CellReloader& operator=(const CellReloader&) = delete;

  // Runs on the io_context thread; `done` is called once, there, possibly later. One reload at
  // a time: another one meanwhile is answered busy.
  void reload(const ParameterOverrides& params, Done done);

 private:
  struct Job;
  void finish(const std::shared_ptr<Job>& job);

  boost::asio::io_context& io_;
  Supervisor& sup_;
  PluginRegistry& plugins_;
  ReloadSettings settings_;
  std::shared_ptr<Job> job_;  // the reload being analysed
  std::thread worker_;
  std::atomic<bool> cancel_{false};
  std::optional<boost::asio::executor_work_guard<boost::asio::io_context::executor_type>> work_;
};

}  // namespace cellvisor::server
