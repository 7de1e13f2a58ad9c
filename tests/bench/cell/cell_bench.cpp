// Simulates the light-machining cell for N workpieces (default 100) in virtual time and prints
// the wall-clock time the simulation took beside the simulated makespan.
//   bench_cell [WORKPIECES] [REPEATS]
#include <cellvisor/clocks.hpp>
#include <cellvisor/server/supervisor.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>

using namespace cellvisor;
using namespace cellvisor::server;

int main(int argc, char** argv) {
  const long workpieces = argc > 1 ? std::atol(argv[1]) : 100;
  const int repeats = argc > 2 ? std::atoi(argv[2]) : 5;
  spdlog::set_level(spdlog::level::warn);
  PluginRegistry plugins;
  plugins.load(std::string(CELLVISOR_PLUGIN_DIR) + "/cellvisor_sim_device.so");
  std::vector<double> wall_ms;
  double makespan = 0;
  std::uint64_t events = 0, done = 0;
  for (int rep = 0; rep < repeats; ++rep) {
    const auto t0 = std::chrono::steady_clock::now();
    boost::asio::io_context io;
    VirtualClock clock;
    Supervisor sup(io, clock, plugins,
                   load_cell(std::string(CELLVISOR_SOURCE_DIR) + "/cells/light-machining.json", {{"workpieces", workpieces}}));
    if (!sup.prepare().empty()) return 2;
    std::uint64_t n = 0;
    sup.subscribe([&](const Event& e) {
      ++n;
      if (e.kind != "state") return;
      const std::string s = e.data["state"];
      if (s == "Idle") boost::asio::post(io, [&] { sup.command(packml::Command::Start); });
      if (s == "Complete" || s == "Held" || s == "Aborted") io.stop();
    });
    sup.bring_up();
    run_virtual(io, clock);
    wall_ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    makespan = to_seconds(sup.statistics().makespan);
    done = sup.statistics().workpieces_done;
    events = n;
  }
  std::sort(wall_ms.begin(), wall_ms.end());
  std::printf("light-machining, %ld workpieces, virtual time: makespan %.1f s simulated (%.2f h), %llu done, "
              "%llu events; wall clock median %.2f ms, min %.2f ms over %d runs\n",
              workpieces, makespan, makespan / 3600, static_cast<unsigned long long>(done),
              static_cast<unsigned long long>(events), wall_ms[wall_ms.size() / 2], wall_ms.front(), repeats);
  return done == static_cast<std::uint64_t>(workpieces) ? 0 : 1;
}
