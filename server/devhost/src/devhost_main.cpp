// cellvisor-devhost: one device plugin in its own process, served over Fast DDS to the
// supervisor that names this host in its cell file ("host": "dds:<name>"), or that started it
// ("host": "process"). docs/distributed.md.
#include <signal.h>
#include <sys/prctl.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/signal_set.hpp>
#include <cellvisor/server/devhost/host.hpp>
#include <cellvisor/server/devhost/link.hpp>
#include <cellvisor/server/plugin_registry.hpp>
#include <cmath>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <iostream>
#include <thread>

int main(int argc, char** argv) {
  using namespace cellvisor::server;
  CLI::App app{"cellvisor-devhost: serves one device plugin over DDS"};
  devhost::HostOptions options;
  std::vector<std::string> plugin_files, plugin_dirs;
  double lease_s = 1.0, watchdog_s = 2.0;
  std::string log;
  bool exit_with_parent = false;
  app.add_option("--name", options.name, "The host's name, as the cell file says dds:<name>")
      ->required();
  app.add_option("--domain", options.domain, "The DDS domain (0 to 232)")
      ->check(CLI::Range(0, 232));
  app.add_option("--plugin", plugin_files, "A plugin file to load (repeatable)");
  app.add_option("--plugin-dir", plugin_dirs,
                 "A folder of cellvisor_*.so plugins (repeatable; default: the installation's)");
  app.add_option("--log", log,
                 "The host's record of the instructions it started and ended (JSON lines)");
  app.add_option("--lease", lease_s,
                 "Seconds of silence after which either end takes the other as gone")
      ->check(CLI::Range(0.1, 60.0));
  app.add_option("--watchdog", watchdog_s,
                 "Seconds a call into the device may take before the host reports it and exits")
      ->check(CLI::Range(0.01, 3600.0));
  app.add_option("--partition", options.partition,
                 "The DDS partition of the cell it serves (the cell file's /dds/partition)");
  std::string dds_profile;
  app.add_option("--dds-profile", dds_profile,
                 "A Fast DDS XML profiles file whose default participant profile (transports, "
                 "discovery, DDS Security) the host's participant takes");
  app.add_flag("--exit-with-parent", exit_with_parent,
               "End when the process that started this one ends (cellvisord's own hosts)");
  CLI11_PARSE(app, argc, argv);
  // Logs on stderr, as cellvisord's: stdout stays free, and a process host's lines land beside
  // its supervisor's.
  spdlog::set_default_logger(spdlog::stderr_color_mt("cellvisor-devhost"));
  spdlog::set_pattern("[%H:%M:%S.%e] [%^%l%$] %v");
  if (auto why = devhost::check_host_name(options.name); !why.empty()) {
    std::cerr << "cellvisor-devhost: --name " << options.name << ": " << why << "\n";
    return 2;
  }
  if (!dds_profile.empty()) {
    try {
      devhost::use_dds_profile(dds_profile);
    } catch (const std::exception& e) {
      std::cerr << "cellvisor-devhost: --dds-profile: " << e.what() << "\n";
      return 3;
    }
  }
  if (exit_with_parent) {
    const pid_t parent = ::getppid();
    ::prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (::getppid() != parent) return 0;  // it ended before we could ask
  }
  options.lease = std::chrono::milliseconds(std::llround(lease_s * 1000));
  options.watchdog = std::chrono::milliseconds(std::llround(watchdog_s * 1000));
  options.log = log;

  PluginRegistry plugins;
  try {
    for (const auto& f : plugin_files) plugins.load(f);
    std::vector<std::filesystem::path> dirs(plugin_dirs.begin(), plugin_dirs.end());
    if (plugin_files.empty() && dirs.empty()) dirs = PluginRegistry::default_directories();
    for (const auto& err : plugins.load_directories(dirs))
      std::cerr << "cellvisor-devhost: plugin refused: " << err << "\n";
  } catch (const std::exception& e) {
    std::cerr << "cellvisor-devhost: " << e.what() << "\n";
    return 3;
  }
  if (plugins.types().empty()) {
    std::cerr << "cellvisor-devhost: no plugin loaded: nothing to serve\n";
    return 3;
  }
  try {
    devhost::Host host(options, plugins);
    boost::asio::io_context signals_io;
    boost::asio::signal_set signals(signals_io, SIGINT, SIGTERM);
    signals.async_wait([&](const boost::system::error_code& ec, int) {
      if (!ec) host.stop();
    });
    std::thread signal_thread([&] { signals_io.run(); });
    std::cerr << "cellvisor-devhost: host " << options.name << " serving on DDS domain "
              << options.domain << std::endl;
    host.run();
    signals.cancel();
    signals_io.stop();
    signal_thread.join();
  } catch (const std::exception& e) {
    std::cerr << "cellvisor-devhost: " << e.what() << "\n";
    return 4;
  }
  return 0;
}
