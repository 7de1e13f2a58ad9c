// Handovers per second between two cells of a line over Fast DDS (server/bus LineLink, over UDP
// on loopback as cellvisord runs them): a sending cell with N finished workpieces in its outgoing
// place and a receiving cell that takes them, each supervisor on an io_context thread of its own
// in this process, each with its own DDS participant. Timed end to end at the sender, from start
// (discovery included) to its last acknowledgement: every workpiece written, received, put into
// the net and acknowledged. No journal (what a journal costs per event is bench_journal's).
//   bench_line [WORKPIECES] [ROUNDS]
#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/post.hpp>
#include <cellvisor/clocks.hpp>
#include <cellvisor/server/bus/line.hpp>
#include <cellvisor/server/supervisor.hpp>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <unistd.h>
#include <string>
#include <thread>
#include <vector>

using namespace cellvisor;
using namespace cellvisor::server;

namespace {

std::string sending(long n, const std::string& partition) {
  return R"({"cell": "send", "dds": {"partition": ")" + partition + R"("},
    "parameters": {"n": {"default": )" + std::to_string(n) + R"(}},
    "handovers": [{"place": "done", "to": "bench/line/in"}],
    "devices": {"idle": {"type": "sim_device", "instructions": {"wait": {"duration_s": 1}}}},
    "net": {"places": {"raw": {"tokens": "${n}", "kind": "workpiece"}, "done": {"kind": "workpiece"}},
            "transitions": {"finish": {"in": {"raw": 1}, "out": {"done": 1}}},
            "final": [{"done": "${n}"}]}})";
}

std::string receiving(long n, const std::string& partition) {
  return R"({"cell": "receive", "dds": {"partition": ")" + partition + R"("},
    "parameters": {"n": {"default": )" + std::to_string(n) + R"(}},
    "handovers": [{"place": "in", "from": "bench/line/in", "expect": "${n}"}],
    "devices": {"idle": {"type": "sim_device", "instructions": {"wait": {"duration_s": 1}}}},
    "net": {"places": {"in": {"kind": "workpiece"}, "got": {"kind": "workpiece"}},
            "transitions": {"take": {"in": {"in": 1}, "out": {"got": 1}}},
            "final": [{"got": "${n}"}]}})";
}

// One cell on a thread of its own, brought up and started.
struct LineCell {
  boost::asio::io_context io;
  RealClock clock;
  std::unique_ptr<Supervisor> sup;
  std::unique_ptr<bus::LineLink> link;
  std::atomic<long> count{0};  // handover.acked (sender) or handover.received (receiver)
  std::atomic<bool> complete{false};
  std::chrono::steady_clock::time_point first, last;  // of the counted events (this cell's thread)
  std::thread thread;

  LineCell(const PluginRegistry& plugins, const std::string& text, int domain) {
    sup = std::make_unique<Supervisor>(io, clock, plugins, parse_cell(text, "bench.json"));
    if (auto d = sup->prepare(); !d.empty()) {
      std::fprintf(stderr, "bench_line: %s\n", d.front().to_string().c_str());
      std::exit(2);
    }
    sup->subscribe([this](const Event& e) {
      if (e.kind == "handover.acked" || e.kind == "handover.received") {
        last = std::chrono::steady_clock::now();
        if (count++ == 0) first = last;
      }
      if (e.kind == "state" && e.data["state"] == "Idle")
        boost::asio::post(io, [this] { sup->command(packml::Command::Start); });
      if (e.kind == "state" && e.data["state"] == "Complete") complete = true;
    });
    link = std::make_unique<bus::LineLink>(io, *sup, bus::LineOptions{domain});
  }
  void run() {
    thread = std::thread([this] {
      auto work = boost::asio::make_work_guard(io);
      sup->bring_up();
      io.run();
    });
  }
  ~LineCell() {
    io.stop();
    if (thread.joinable()) thread.join();
    link.reset();
  }
};

}  // namespace

int main(int argc, char** argv) {
  const long n = argc > 1 ? std::atol(argv[1]) : 2000;
  const int rounds = argc > 2 ? std::atoi(argv[2]) : 3;
  spdlog::set_level(spdlog::level::warn);
  PluginRegistry plugins;
  plugins.load(SIM_DEVICE_PLUGIN);
  std::vector<double> rates;
  for (int r = 0; r < rounds; ++r) {
    const std::string partition = "bench_line_" + std::to_string(::getpid()) + "_" + std::to_string(r);
    LineCell receiver(plugins, receiving(n, partition), 145);
    LineCell sender(plugins, sending(n, partition), 145);
    const auto t0 = std::chrono::steady_clock::now();
    receiver.run();
    sender.run();
    const auto limit = t0 + std::chrono::seconds(120);
    while (!(sender.complete && receiver.complete) && std::chrono::steady_clock::now() < limit)
      std::this_thread::sleep_for(std::chrono::microseconds(200));
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (!sender.complete || !receiver.complete) {
      std::fprintf(stderr, "bench_line: round %d did not finish: %ld acknowledged, %ld received\n",
                   r, sender.count.load(), receiver.count.load());
      return 1;
    }
    // End to end, discovery and the resend that finds the receiver matched included; and from
    // the first acknowledgement to the last (a burst when the workpieces were waiting already).
    const double burst = std::chrono::duration<double>(sender.last - sender.first).count();
    rates.push_back(static_cast<double>(n) / s);
    std::printf("  round %d: %ld workpieces handed over and acknowledged in %.3f s from start "
                "(%.0f /s); the acknowledgements came within %.3f s\n", r, n, s, rates.back(), burst);
  }
  std::sort(rates.begin(), rates.end());
  std::printf("handovers between two cells over Fast DDS (UDP loopback), %ld workpieces x %d rounds:"
              " median %.0f per second end to end\n", n, rounds, rates[rates.size() / 2]);
  return 0;
}
