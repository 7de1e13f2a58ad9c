// What a device host costs per instruction: one instruction dispatched by the supervisor to a
// device and completed, in real time, with the device in cellvisord's process (on its own
// thread) against the same device in a process host (cellvisor-devhost, over Fast DDS shared
// memory), interleaved in one run. The device is the stall test plugin with "duration_s": 0,
// completing inside execute(), so the figures are the round trip's own. Prints the median and
// the 99th percentile of each, and the difference of the medians.
//   bench_devhost [INSTRUCTIONS] [ROUNDS]
#include <spdlog/spdlog.h>

#include <algorithm>
#include <boost/asio/executor_work_guard.hpp>
#include <cellvisor/clocks.hpp>
#include <cellvisor/server/supervisor.hpp>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

using namespace cellvisor;
using namespace cellvisor::server;

namespace {

// One device, one transition that gives its token back: the supervisor dispatches for ever.
std::string cell(bool hosted) {
  return std::string(R"({
  "cell": "bench",
  "devices": {"dev": {"type": "stall", "duration_s": 0)") +
         (hosted ? R"(, "host": "process")" : "") + R"(}},
  "net": {
    "places": {"p": {"tokens": 1}},
    "transitions": {"t": {"in": {"p": 1}, "out": {"p": 1}, "do": {"device": "dev", "instruction": "work"}}}
  }
})";
}

// Wall-clock nanoseconds of each of `n` instructions (start to completion, one at a time).
std::vector<double> round_trips(const PluginRegistry& plugins, bool hosted, long n) {
  boost::asio::io_context io;
  RealClock clock;
  SupervisorOptions o;
  o.hosting.program = DEVHOST_PROGRAM;
  o.hosting.domain = 144;
  Supervisor sup(io, clock, plugins, parse_cell(cell(hosted), "bench.json"), o);
  if (auto d = sup.prepare(); !d.empty()) {
    std::fprintf(stderr, "bench_devhost: %s\n", d.front().to_string().c_str());
    std::exit(2);
  }
  std::vector<double> out;
  out.reserve(static_cast<std::size_t>(n));
  std::chrono::steady_clock::time_point started;
  sup.subscribe([&](const Event& e) {
    if (e.kind == "state" && e.data["state"] == "Idle")
      boost::asio::post(io, [&] { sup.command(packml::Command::Start); });
    if (e.kind == "step.start") started = std::chrono::steady_clock::now();
    if (e.kind == "step.complete") {
      out.push_back(
          std::chrono::duration<double, std::nano>(std::chrono::steady_clock::now() - started).count());
      if (static_cast<long>(out.size()) == n) io.stop();
    }
  });
  auto work = boost::asio::make_work_guard(io);
  sup.bring_up();
  io.run();
  return out;
}

double quantile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<std::size_t>(q * static_cast<double>(v.size())))];
}

}  // namespace

int main(int argc, char** argv) {
  const long n = argc > 1 ? std::atol(argv[1]) : 2000;
  const int rounds = argc > 2 ? std::atoi(argv[2]) : 3;
  spdlog::set_level(spdlog::level::warn);
  PluginRegistry plugins;
  plugins.load(STALL_PLUGIN);
  std::vector<double> local, hosted;
  for (int r = 0; r < rounds; ++r) {
    auto a = round_trips(plugins, false, n);
    auto b = round_trips(plugins, true, n);
    local.insert(local.end(), a.begin(), a.end());
    hosted.insert(hosted.end(), b.begin(), b.end());
  }
  const double lm = quantile(local, 0.5), l99 = quantile(local, 0.99);
  const double hm = quantile(hosted, 0.5), h99 = quantile(hosted, 0.99);
  std::printf("instruction round trip, %ld instructions x %d rounds, interleaved\n", n, rounds);
  std::printf("  in cellvisord (device thread): median %8.1f us   p99 %8.1f us\n", lm / 1e3, l99 / 1e3);
  std::printf("  in a process host (Fast DDS):  median %8.1f us   p99 %8.1f us\n", hm / 1e3, h99 / 1e3);
  std::printf("  cost of isolation per instruction (medians): %.1f us\n", (hm - lm) / 1e3);
  return 0;
}
