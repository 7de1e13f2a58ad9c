// What it costs that a stuck device cannot hold the supervisor: one instruction dispatched to a
// device and completed, in real time, with the device on a thread of its own (the call posted
// there and the completion posted back) against the device on the supervisor's thread (the call
// made directly, as before device threads), interleaved in one run. Also what the watchdog's
// timing of a call costs by itself. The device is the stall test plugin with "duration_s": 0,
// completing inside execute(), so the figures are the supervisor's own.
//   bench_device_thread [INSTRUCTIONS] [ROUNDS]
#include <spdlog/spdlog.h>

#include <algorithm>
#include <boost/asio/executor_work_guard.hpp>
#include <cellvisor/clocks.hpp>
#include <cellvisor/server/device_thread.hpp>
#include <cellvisor/server/supervisor.hpp>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <vector>

using namespace cellvisor;
using namespace cellvisor::server;

namespace {

// One device, one transition that gives its token back: the supervisor dispatches for ever.
const char* kCell = R"({
  "cell": "bench",
  "devices": {"dev": {"type": "stall", "duration_s": 0}},
  "net": {
    "places": {"p": {"tokens": 1}},
    "transitions": {"t": {"in": {"p": 1}, "out": {"p": 1}, "do": {"device": "dev", "instruction": "work"}}}
  }
})";

// Wall-clock nanoseconds per instruction for `n` instructions.
double per_instruction(const PluginRegistry& plugins, bool threads, long n) {
  boost::asio::io_context io;
  RealClock clock;
  SupervisorOptions o;
  o.device_threads = threads;
  Supervisor sup(io, clock, plugins, parse_cell(kCell, "bench.json"), o);
  if (!sup.prepare().empty()) std::exit(2);
  long done = 0;
  std::chrono::steady_clock::time_point t0, t1;
  sup.subscribe([&](const Event& e) {
    if (e.kind == "state" && e.data["state"] == "Idle")
      boost::asio::post(io, [&] { sup.command(packml::Command::Start); });
    if (e.kind == "state" && e.data["state"] == "Execute") t0 = std::chrono::steady_clock::now();
    if (e.kind == "step.complete" && ++done == n) {
      t1 = std::chrono::steady_clock::now();
      io.stop();
    }
  });
  // The device's thread is where the work is while the supervisor waits for a completion.
  auto work = boost::asio::make_work_guard(io);
  sup.bring_up();
  io.run();
  return std::chrono::duration<double, std::nano>(t1 - t0).count() / static_cast<double>(n);
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  const long n = argc > 1 ? std::atol(argv[1]) : 20000;
  const int rounds = argc > 2 ? std::atoi(argv[2]) : 5;
  spdlog::set_level(spdlog::level::warn);
  PluginRegistry plugins;
  plugins.load(STALL_PLUGIN);

  std::vector<double> direct, threaded;
  for (int r = 0; r < rounds; ++r) {
    direct.push_back(per_instruction(plugins, false, n));
    threaded.push_back(per_instruction(plugins, true, n));
  }
  // The watchdog's share: the bracket around every call (two uncontended lock pairs).
  CallMonitor monitor;
  const long m = 10'000'000;
  const auto t0 = std::chrono::steady_clock::now();
  for (long i = 0; i < m; ++i) {
    monitor.begin("execute()");
    monitor.end();
  }
  const double bracket =
      std::chrono::duration<double, std::nano>(std::chrono::steady_clock::now() - t0).count() / m;

  std::printf(
      "one instruction dispatched and completed, real time, %ld instructions x %d rounds "
      "(median)\n",
      n, rounds);
  std::printf("  device on the supervisor's thread (direct call):  %8.0f ns\n", median(direct));
  std::printf("  device on a thread of its own (posted there/back): %8.0f ns\n", median(threaded));
  std::printf("  cost of the thread hop:                            %8.0f ns per instruction\n",
              median(threaded) - median(direct));
  std::printf(
      "  watchdog timing of one call (begin + end):         %8.1f ns (in both figures above)\n",
      bracket);
  return 0;
}
