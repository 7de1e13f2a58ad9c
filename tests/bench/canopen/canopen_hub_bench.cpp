// The CSP stream over a real bus, in real time: 7 CiA 402 drives in a cellvisor-drive-sim
// process, the master here. By default the bus is a cellvisor-canhub process (socketcand protocol
// on TCP loopback) on this machine; with --bus socketcan:IFACE it is the kernel's SocketCAN
// (vcan0 in the QEMU guest of tests/vm, where tests/bench/canopen/vm_bench.sh runs it). A
// listener on its own thread and connection (one more node on the bus) records when each SYNC
// and each set-point RPDO arrives: the SYNC period as a node on the bus sees it (p50, p99, max),
// the set-point latency after its SYNC, and the largest gap between two heartbeats of a drive as
// the master sees them (what the heartbeat timeout must cover). Each figure is taken idle and
// with a busy neighbour: one spinning process per core beside it. Then SDO round trips per
// second over the virtual bus and over the real one, idle and busy. Figures are printed, never
// asserted. Run build/bin/canopen_hub_bench [--bus socketcan:IFACE] [--drive-sim PATH]
// [--seconds N] (scripts/bench.sh runs it both ways).
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>
#include <cellvisor/can/bus.hpp>
#include <cellvisor/canopen/cia402_drive.hpp>
#include <cellvisor/canopen/master.hpp>
#include <cellvisor/canopen/simulated_drive.hpp>
#include <cellvisor/clocks.hpp>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "process.hpp"

using namespace cellvisor;
using namespace cellvisor::canopen;
using namespace std::chrono_literals;
using Steady = std::chrono::steady_clock;

namespace {

constexpr int kAxes = 7;

// One spinning process per core: a neighbour that wants all the CPU there is.
class BusyNeighbour {
 public:
  explicit BusyNeighbour(unsigned n) {
    for (unsigned i = 0; i < n; ++i) {
      const pid_t p = fork();
      if (p == 0) {
        volatile std::uint64_t x = 0;
        for (;;) x = x + 1;
      }
      pids_.push_back(p);
    }
  }
  ~BusyNeighbour() {
    for (auto p : pids_) ::kill(p, SIGKILL);
    for (auto p : pids_) waitpid(p, nullptr, 0);
  }

 private:
  std::vector<pid_t> pids_;
};

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, std::size_t(p * double(v.size())))];
}
double maximum(const std::vector<double>& v) {
  return v.empty() ? 0 : *std::max_element(v.begin(), v.end());
}

// The hub's bus as one more node sees it, on a thread of its own.
class Listener {
 public:
  explicit Listener(const std::string& uri) {
    bus_ = can::open_bus(uri, io_.get_executor(), clock_);
    bus_->on_receive([this](const can::Frame& f) {
      const auto now = Steady::now();
      std::lock_guard lock(m_);
      if (!recording_) return;
      if (f.id == 0x080) {
        syncs_.push_back(now);
      } else if (f.id == 0x201 && !syncs_.empty()) {
        // Axis 1's set-point: sent by the master right after the SYNC it follows.
        latencies_.push_back(
            std::chrono::duration<double, std::micro>(now - syncs_.back()).count());
      }
    });
    thread_ = std::thread([this] {
      auto work = boost::asio::make_work_guard(io_);
      io_.run();
    });
  }
  ~Listener() {
    boost::asio::post(io_, [this] {
      bus_->close();
      io_.stop();
    });
    thread_.join();
  }
  bool open() const { return bus_->state() == can::BusState::active; }
  void record(bool on) {
    std::lock_guard lock(m_);
    recording_ = on;
    if (on) {
      syncs_.clear();
      latencies_.clear();
    }
  }
  std::vector<double> periods_us() {
    std::lock_guard lock(m_);
    std::vector<double> v;
    for (std::size_t i = 1; i < syncs_.size(); ++i)
      v.push_back(std::chrono::duration<double, std::micro>(syncs_[i] - syncs_[i - 1]).count());
    return v;
  }
  std::vector<double> latencies_us() {
    std::lock_guard lock(m_);
    return latencies_;
  }

 private:
  boost::asio::io_context io_;
  RealClock clock_;
  std::unique_ptr<can::Bus> bus_;
  std::thread thread_;
  std::mutex m_;
  bool recording_ = false;
  std::vector<Steady::time_point> syncs_;
  std::vector<double> latencies_;
};

struct Loop {
  boost::asio::io_context io;
  RealClock clock;
  boost::asio::executor_work_guard<boost::asio::io_context::executor_type> work{io.get_executor()};
  bool run_until(const std::function<bool()>& pred, Duration limit) {
    const auto deadline = clock.now() + limit;
    while (!pred()) {
      if (clock.now() >= deadline) return false;
      io.run_one_for(1ms);
    }
    return true;
  }
  void run_for(Duration d) {
    run_until([] { return false; }, d);
  }
  bool all(std::vector<std::unique_ptr<Cia402Drive>>& drives,
           const std::function<void(Cia402Drive&, DoneHandler)>& op) {
    // Shared with the handlers: one that completes after a timeout here finds it still there.
    struct Tally {
      std::size_t done = 0;
      bool ok = true;
    };
    auto tally = std::make_shared<Tally>();
    for (auto& d : drives)
      op(*d, [tally](const Status& s) {
        if (!s) {
          std::fprintf(stderr, "%s\n", s.message.c_str());
          tally->ok = false;
        }
        ++tally->done;
      });
    return run_until([&] { return tally->done == drives.size(); }, 60s) && tally->ok;
  }
};

struct CspRow {
  std::string what;
  double period_p50 = 0, period_p99 = 0, period_max = 0;
  double latency_p50 = 0, latency_p99 = 0, latency_max = 0;
  double heartbeat_gap_max_ms = 0;
  std::uint64_t overruns = 0, syncs = 0;
};

std::optional<CspRow> run_csp(const std::string& uri, double rate_hz, Duration measure,
                              unsigned busy) {
  Loop loop;
  auto bus = can::open_bus(uri, loop.io.get_executor(), loop.clock);
  Master master(*bus, loop.clock, loop.io.get_executor());
  Listener listener(uri);
  bool open = false;
  master.when_bus_open([&](const Status& s) { open = s.ok(); }, 5s);
  if (!loop.run_until([&] { return open && listener.open(); }, 6s)) return std::nullopt;
  master.produce_heartbeat(100ms);
  std::vector<std::unique_ptr<Cia402Drive>> drives;
  for (int i = 1; i <= kAxes; ++i) {
    Cia402Options o;
    o.name = "axis" + std::to_string(i);
    o.sync_tpdo = true;
    o.feedback_ms = 20;
    // Generous here: the figures say what the timeouts must cover, the bench must not stop.
    o.heartbeat_timeout_ms = 5000;
    o.master_heartbeat_timeout_ms = 5000;
    o.sdo_timeout = 3s;  // the master's 500 ms is too short for an emulated guest
    drives.push_back(std::make_unique<Cia402Drive>(master, NodeId(i), o));
  }
  // However the run ends, put the drives in pre-operational (SDO only) so that their PDOs do not
  // crowd what comes next. On a set-up failure this runs before any handler below is registered;
  // the measured run does it itself while its handlers' variables still exist.
  struct QuietDrives {
    Loop& loop;
    Master& master;
    bool pending = true;
    void now() {
      if (!pending) return;
      pending = false;
      master.nmt(NmtCommand::enter_preoperational, 0);
      loop.run_for(2s);  // a slow drive process drains what queued in its sockets meanwhile
    }
    ~QuietDrives() { now(); }
  } quiet_drives{loop, master};
  // A slow guest can drop a frame from a socket it does not read in time: retry the reset.
  if (!loop.all(drives, [&](Cia402Drive& d, DoneHandler h) {
        auto attempt = std::make_shared<std::function<void(int)>>();
        *attempt = [&master, node = d.node(), h, attempt](int left) {
          master.reset_node(
              node,
              [h, attempt, left](const Status& s) {
                if (s || left == 0) {
                  h(s);
                  *attempt = nullptr;  // breaks the cycle
                } else {
                  (*attempt)(left - 1);
                }
              },
              5s);
        };
        (*attempt)(2);
      }))
    return std::nullopt;
  if (!loop.all(drives, [](Cia402Drive& d, DoneHandler h) { d.configure(h); })) return std::nullopt;
  if (!loop.all(drives, [](Cia402Drive& d, DoneHandler h) { d.enable(h); })) return std::nullopt;
  const auto period =
      std::chrono::duration_cast<Duration>(std::chrono::duration<double>(1.0 / rate_hz));
  master.start_sync(period);
  if (!loop.all(drives, [](Cia402Drive& d, DoneHandler h) { d.start_csp(h); })) return std::nullopt;
  const auto t0 = loop.clock.now();
  master.on_sync([&](std::uint64_t) {
    const double t = to_seconds(loop.clock.now() - t0);
    for (std::size_t i = 0; i < drives.size(); ++i)
      drives[i]->set_target(std::int32_t(20'000 * std::sin(M_PI * t + double(i))));
  });
  // Heartbeat gaps of the drives, as the master receives them.
  std::vector<std::optional<Steady::time_point>> last_hb(kAxes + 1);
  double worst_gap = 0;
  bool recording = false;
  master.on_frame([&](const can::Frame& f) {
    if (f.id < 0x701 || f.id > 0x700 + kAxes) return;
    const auto now = Steady::now();
    auto& last = last_hb[f.id - 0x700];
    if (recording && last)
      worst_gap =
          std::max(worst_gap, std::chrono::duration<double, std::milli>(now - *last).count());
    last = now;
  });
  std::optional<BusyNeighbour> neighbour;
  if (busy) neighbour.emplace(busy);
  loop.run_for(300ms);
  const auto overruns0 = master.sync_overruns();
  const auto syncs0 = master.sync_count();
  listener.record(true);
  recording = true;
  loop.run_for(measure);
  listener.record(false);
  CspRow r;
  r.what = busy ? "busy neighbour (" + std::to_string(busy) + " spinning processes)" : "idle";
  const auto periods = listener.periods_us();
  const auto latencies = listener.latencies_us();
  r.period_p50 = percentile(periods, 0.5);
  r.period_p99 = percentile(periods, 0.99);
  r.period_max = maximum(periods);
  r.latency_p50 = percentile(latencies, 0.5);
  r.latency_p99 = percentile(latencies, 0.99);
  r.latency_max = maximum(latencies);
  r.heartbeat_gap_max_ms = worst_gap;
  r.overruns = master.sync_overruns() - overruns0;
  r.syncs = master.sync_count() - syncs0;
  neighbour.reset();
  for (auto& d : drives) d->stop_csp();
  master.stop_sync();
  quiet_drives.now();
  return r;
}

// SDO reads of the statusword, one after the other, for `measure`.
double sdo_rate(Loop& loop, Master& master, NodeId node, Duration measure) {
  std::uint64_t n = 0;
  bool failed = false;
  const auto end = loop.clock.now() + measure;
  std::function<void()> next = [&] {
    master.sdo_read(node, 0x6041, 0, [&](const Status& s, std::uint64_t) {
      if (!s) failed = true;
      ++n;
      if (loop.clock.now() < end && !failed) next();
    });
  };
  const auto t0 = loop.clock.now();
  next();
  loop.run_until([&] { return loop.clock.now() >= end || failed; }, measure + 2s);
  loop.run_for(50ms);
  return failed ? -1 : double(n) / to_seconds(loop.clock.now() - t0 - 50ms);
}

double sdo_virtual(unsigned busy) {
  Loop loop;
  static int run = 0;
  const std::string uri = "virtual:bench-sdo-rt-" + std::to_string(++run);
  auto mb = can::open_bus(uri, loop.io.get_executor(), loop.clock);
  auto db = can::open_bus(uri, loop.io.get_executor(), loop.clock);
  Master master(*mb, loop.clock, loop.io.get_executor());
  SimulatedDriveOptions so;
  so.node = 1;
  SimulatedDrive sim(*db, loop.clock, loop.io.get_executor(), so);
  sim.power_on();
  std::optional<BusyNeighbour> neighbour;
  if (busy) neighbour.emplace(busy);
  return sdo_rate(loop, master, 1, 2s);
}

// SDO round trips over a real bus (the hub or SocketCAN) to node 1 in the drive process.
double sdo_real(const std::string& uri, unsigned busy) {
  Loop loop;
  auto bus = can::open_bus(uri, loop.io.get_executor(), loop.clock);
  Master master(*bus, loop.clock, loop.io.get_executor());
  bool open = false;
  master.when_bus_open([&](const Status& s) { open = s.ok(); }, 5s);
  if (!loop.run_until([&] { return open; }, 6s)) return -1;
  std::optional<BusyNeighbour> neighbour;
  if (busy) neighbour.emplace(busy);
  return sdo_rate(loop, master, 1, 2s);
}

int usage(const char* why) {
  std::fprintf(
      stderr,
      "canopen_hub_bench: %s\n"
      "usage: canopen_hub_bench [--bus socketcan:IFACE] [--drive-sim PATH] [--seconds N]\n",
      why);
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  std::string bus_arg;  // empty: a cellvisor-canhub process of our own
  std::string drive_sim = CELLVISOR_DRIVE_SIM;
  // A copy next to this program wins (the VM guest has no build tree).
  if (const auto beside =
          std::filesystem::read_symlink("/proc/self/exe").parent_path() / "cellvisor-drive-sim";
      std::filesystem::exists(beside))
    drive_sim = beside.string();
  int seconds = 5;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (i + 1 >= argc) return usage(("missing value after " + a).c_str());
    if (a == "--bus") {
      bus_arg = argv[++i];
      if (bus_arg.rfind("socketcan:", 0) != 0) return usage("--bus takes socketcan:IFACE");
    } else if (a == "--drive-sim") {
      drive_sim = argv[++i];
    } else if (a == "--seconds") {
      seconds = std::atoi(argv[++i]);
      if (seconds <= 0) return usage("--seconds takes a positive number");
    } else {
      return usage(("unknown option " + a).c_str());
    }
  }
  if (!std::filesystem::exists(drive_sim)) {
    std::fprintf(stderr, "canopen_hub_bench: no cellvisor-drive-sim at %s\n", drive_sim.c_str());
    return 1;
  }
  std::optional<cotest::Process> hub;
  std::string uri = bus_arg;
  const std::string iface = bus_arg.empty() ? "" : bus_arg.substr(std::strlen("socketcan:"));
  std::string bus_words = "over the kernel's SocketCAN on " + iface;
  if (bus_arg.empty()) {
    hub.emplace(std::vector<std::string>{CELLVISOR_CANHUB, "--listen", "127.0.0.1:0", "--quiet"});
    const auto listening = hub->read_line(5000ms);
    if (!listening) {
      std::fprintf(stderr, "cellvisor-canhub did not start\n");
      return 1;
    }
    uri = "socketcand:127.0.0.1:" + listening->substr(listening->rfind(':') + 1) + "/bench";
    bus_words = "over a cellvisor-canhub process (socketcand protocol on TCP loopback)";
  }
  std::vector<std::string> args = {drive_sim, "--bus", uri, "--heartbeat-ms", "100"};
  for (int i = 1; i <= kAxes; ++i) {
    args.push_back("--node");
    args.push_back(std::to_string(i));
  }
  cotest::Process sims(args);
  for (int i = 0; i < kAxes; ++i) {
    if (!sims.read_line(15000ms)) {  // "node N booted"
      std::fprintf(stderr, "cellvisor-drive-sim on %s did not boot its drives\n", uri.c_str());
      return 1;
    }
  }

  const unsigned cores = std::max(1u, std::thread::hardware_concurrency());
  const double rate = 250;
  std::printf(
      "CSP at %.0f Hz (period %.0f us), %d axes in one cellvisor-drive-sim process, %s, real time, "
      "%u "
      "cores; the period and the set-point latency (axis 1's RPDO after its SYNC) as a separate "
      "node on the "
      "bus receives them\n",
      rate, 1e6 / rate, kAxes, bus_words.c_str(), cores);
  std::printf("%-40s %9s %9s %9s %10s %10s %10s %10s %9s\n", "", "per_p50us", "per_p99us",
              "per_max_us", "lat_p50us", "lat_p99us", "lat_max_us", "hb_gap_ms", "overruns");
  for (unsigned busy : {0u, cores}) {
    auto r = run_csp(uri, rate, std::chrono::seconds(seconds), busy);
    if (!r) {
      // An emulated guest can lose a frame from a socket its drive process reads too late.
      std::fprintf(stderr, "canopen_hub_bench: the set-up of the drives failed; once more\n");
      r = run_csp(uri, rate, std::chrono::seconds(seconds), busy);
    }
    if (!r) {
      std::printf("%-40s set-up failed\n", busy ? "busy neighbour" : "idle");
      continue;
    }
    std::printf("%-40s %9.0f %9.0f %10.0f %10.0f %10.0f %10.0f %10.1f %5llu/%llu\n",
                r->what.c_str(), r->period_p50, r->period_p99, r->period_max, r->latency_p50,
                r->latency_p99, r->latency_max, r->heartbeat_gap_max_ms,
                static_cast<unsigned long long>(r->overruns),
                static_cast<unsigned long long>(r->syncs));
  }
  std::printf("\nSDO round trips per second (expedited upload of 0x6041, one at a time)\n");
  std::printf("%-58s %10s %10s\n", "", "idle", "busy");
  std::printf("%-58s %10.0f %10.0f\n", "virtual bus, drive in process, no timing model",
              sdo_virtual(0), sdo_virtual(cores));
  const std::string real = hub ? "socketcand hub, drive in another process"
                               : "SocketCAN " + iface + ", drive in another process";
  std::printf("%-58s %10.0f %10.0f\n", real.c_str(), sdo_real(uri, 0), sdo_real(uri, cores));
  if (std::getenv("CELLVISOR_IN_VM") != nullptr)
    std::printf(
        "(in the QEMU guest of tests/vm: one emulated CPU (TCG), its clock and scheduler those of "
        "the guest; "
        "the figures say how the stack behaves there, not what a real machine's kernel does)\n");
  return 0;
}
