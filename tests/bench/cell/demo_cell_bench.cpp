// The demo's default cell (cells/light-machining-real.json: both robots modular_robot, the stage
// a linear_stage, every drive a simulated CiA 402 drive on a virtual bus) simulated in virtual
// time, as scripts/demo.sh runs it, for each batch size given (default 4 and 100 workpieces):
// prints the wall-clock time beside the simulated makespan.
//   bench_demo_cell [WORKPIECES...]
#include <spdlog/spdlog.h>

#include <cellvisor/clocks.hpp>
#include <cellvisor/server/supervisor.hpp>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <vector>

using namespace cellvisor;
using namespace cellvisor::server;

int main(int argc, char** argv) {
  std::vector<long> batches;
  for (int i = 1; i < argc; ++i) batches.push_back(std::atol(argv[i]));
  if (batches.empty()) batches = {4, 100};
  spdlog::set_level(spdlog::level::warn);
  PluginRegistry plugins;
  for (const char* p : {"modular_robot", "linear_stage"})
    plugins.load(std::string(CELLVISOR_PLUGIN_DIR) + "/cellvisor_" + p + ".so");
  int status = 0;
  for (long workpieces : batches) {
    const auto t0 = std::chrono::steady_clock::now();
    boost::asio::io_context io;
    VirtualClock clock;
    Supervisor sup(io, clock, plugins,
                   load_cell(std::string(CELLVISOR_SOURCE_DIR) + "/cells/light-machining-real.json",
                             {{"workpieces", workpieces}}));
    if (!sup.prepare().empty()) return 2;
    const auto prepared = std::chrono::steady_clock::now();
    sup.subscribe([&](const Event& e) {
      if (e.kind != "state") return;
      const std::string s = e.data["state"];
      if (s == "Idle") boost::asio::post(io, [&] { sup.command(packml::Command::Start); });
      if (s == "Complete" || s == "Held" || s == "Aborted") io.stop();
    });
    sup.bring_up();
    run_virtual(io, clock);
    const auto t1 = std::chrono::steady_clock::now();
    const double wall = std::chrono::duration<double>(t1 - t0).count();
    const double load = std::chrono::duration<double>(prepared - t0).count();
    const double makespan = to_seconds(sup.statistics().makespan);
    const auto done = sup.statistics().workpieces_done;
    std::printf(
        "light-machining-real, %ld workpieces, virtual time: %llu done, makespan %.1f s simulated; "
        "wall clock %.2f s (of which loading and checking %.2f s), %.0fx faster than real time\n",
        workpieces, static_cast<unsigned long long>(done), makespan, wall, load, makespan / wall);
    std::fflush(stdout);
    if (done != static_cast<std::uint64_t>(workpieces)) status = 1;
  }
  return status;
}
