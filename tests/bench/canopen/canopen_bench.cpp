// SDO round trips per second, and the CSP cycle as 7 simulated drives see it on one virtual
// bus with the 1 Mbit/s timing model: period p50/p99/max, SYNC latency, missed set-points and
// the bus load, for a sweep of cycle rates, with the highest rate the bus sustains.
#include <benchmark/benchmark.h>
#include <boost/asio/io_context.hpp>
#include <cellvisor/can/bus.hpp>
#include <cellvisor/canopen/cia402_drive.hpp>
#include <cellvisor/canopen/master.hpp>
#include <cellvisor/canopen/simulated_drive.hpp>
#include <cellvisor/clocks.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

using namespace cellvisor;
using namespace cellvisor::canopen;
using namespace std::chrono_literals;

namespace {

template <class ClockT>
struct Cell {
  boost::asio::io_context io;
  ClockT clock;
  boost::asio::executor_work_guard<boost::asio::io_context::executor_type> work{io.get_executor()};
  std::unique_ptr<can::Bus> master_bus;
  std::unique_ptr<can::Bus> spy_bus;
  std::unique_ptr<Master> master;
  std::vector<std::unique_ptr<can::Bus>> buses;
  std::vector<std::unique_ptr<SimulatedDrive>> sims;
  std::vector<std::unique_ptr<Cia402Drive>> drives;
  std::uint64_t spy_bits = 0;

  Cell(const std::string& uri, int n, std::uint32_t bitrate, bool sync_tpdo) {
    can::BusOptions bo;
    bo.bitrate = bitrate;
    master_bus = can::open_bus(uri, io.get_executor(), clock, bo);
    spy_bus = can::open_bus(uri, io.get_executor(), clock, bo);
    spy_bus->on_receive([this](const can::Frame& f) { spy_bits += can::frame_bits(f); });
    master = std::make_unique<Master>(*master_bus, clock, io.get_executor());
    for (int i = 1; i <= n; ++i) {
      buses.push_back(can::open_bus(uri, io.get_executor(), clock, bo));
      SimulatedDriveOptions so;
      so.node = NodeId(i);
      so.record_sync = true;
      sims.push_back(std::make_unique<SimulatedDrive>(*buses.back(), clock, io.get_executor(), so));
      sims.back()->power_on();
      Cia402Options o;
      o.name = "axis" + std::to_string(i);
      o.sync_tpdo = sync_tpdo;
      o.feedback_ms = 20;
      drives.push_back(std::make_unique<Cia402Drive>(*master, NodeId(i), o));
    }
  }

  bool run_until(const std::function<bool()>& pred, Duration limit) {
    const TimePoint deadline = clock.now() + limit;
    while (!pred()) {
      if (clock.now() >= deadline) return false;
      if constexpr (std::is_same_v<ClockT, VirtualClock>) {
        if (io.poll() == 0 && !clock.advance()) return pred();
      } else {
        io.run_one_for(1ms);
      }
    }
    return true;
  }
  bool all(const std::function<void(Cia402Drive&, DoneHandler)>& op) {
    std::size_t done = 0;
    bool ok = true;
    for (auto& d : drives)
      op(*d, [&](const Status& s) {
        if (!s) {
          std::fprintf(stderr, "%s\n", s.message.c_str());
          ok = false;
        }
        ++done;
      });
    return run_until([&] { return done == drives.size(); }, 30s) && ok;
  }
};

void BM_SdoRoundTrip(benchmark::State& state) {
  const auto bitrate = std::uint32_t(state.range(0));
  Cell<VirtualClock> cell("virtual:bench-sdo-" + std::to_string(bitrate), 1, bitrate, false);
  cell.run_until([] { return false; }, 10ms);
  const auto t0 = cell.clock.now();
  std::uint64_t n = 0;
  for (auto _ : state) {
    bool done = false;
    cell.master->sdo_read(1, 0x6041, 0, [&](const Status& s, std::uint64_t) {
      if (!s) state.SkipWithError(s.message.c_str());
      done = true;
    });
    cell.run_until([&] { return done; }, 1s);
    ++n;
  }
  const double virtual_s = to_seconds(cell.clock.now() - t0);
  state.SetItemsProcessed(std::int64_t(n));
  if (virtual_s > 0) state.counters["bus_round_trips_per_s"] = double(n) / virtual_s;
}
BENCHMARK(BM_SdoRoundTrip)->Arg(0)->Arg(1'000'000)->ArgNames({"bitrate"});

struct CspFigures {
  double rate_hz = 0;
  double p50_us = 0, p99_us = 0, max_us = 0, min_us = 0;
  double latency_p50_us = 0, latency_max_us = 0;
  double load = 0;
  double bits_per_cycle = 0;
  std::uint64_t missed = 0, cycles = 0;
  std::uint64_t dropped = 0;
};

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, std::size_t(std::ceil(p * double(v.size()))) - (p > 0 ? 1 : 0))];
}

template <class ClockT>
std::optional<CspFigures> run_csp(double rate_hz, int axes, Duration measure) {
  static int run = 0;
  Cell<ClockT> cell("virtual:bench-csp-" + std::to_string(++run), axes, 1'000'000, true);
  cell.master->produce_heartbeat(100ms);
  if (!cell.all([](Cia402Drive& d, DoneHandler h) { d.configure(h); })) return std::nullopt;
  if (!cell.all([](Cia402Drive& d, DoneHandler h) { d.enable(h); })) return std::nullopt;
  const Duration period = std::chrono::duration_cast<Duration>(std::chrono::duration<double>(1.0 / rate_hz));
  cell.master->start_sync(period);
  if (!cell.all([](Cia402Drive& d, DoneHandler h) { d.start_csp(h); })) return std::nullopt;
  std::vector<TimePoint> sent;
  std::uint64_t k = 0;
  cell.master->on_sync([&](std::uint64_t) {
    sent.push_back(cell.clock.now());
    ++k;
    // A slow sine on every axis: 20000 increments at 0.5 Hz, well inside the drives' limits.
    for (std::size_t i = 0; i < cell.drives.size(); ++i)
      cell.drives[i]->set_target(std::int32_t(20'000 * std::sin(M_PI * to_seconds(cell.clock.now()) + double(i))));
  });
  cell.run_until([] { return false; }, 200ms);  // settle
  std::vector<std::size_t> start_index;
  std::vector<std::uint64_t> missed0;
  for (auto& s : cell.sims) {
    start_index.push_back(s->sync_times().size());
    missed0.push_back(s->missed_setpoints());
  }
  const auto bits0 = cell.spy_bits;
  const auto sent0 = sent.size();
  const auto dropped0 = cell.master_bus->statistics().tx_dropped;
  const auto t0 = cell.clock.now();
  cell.run_until([] { return false; }, measure);
  const double seconds = to_seconds(cell.clock.now() - t0);
  CspFigures f;
  f.rate_hz = rate_hz;
  std::vector<double> periods, latencies;
  for (std::size_t i = 0; i < cell.sims.size(); ++i) {
    const auto& t = cell.sims[i]->sync_times();
    for (std::size_t j = start_index[i] + 1; j < t.size(); ++j) periods.push_back(to_seconds(t[j] - t[j - 1]) * 1e6);
    f.missed += cell.sims[i]->missed_setpoints() - missed0[i];
  }
  // SYNC latency of axis 1: sent by the master to seen by the drive.
  const auto& t1 = cell.sims[0]->sync_times();
  for (std::size_t j = start_index[0]; j < t1.size(); ++j) {
    const std::size_t s = sent0 + (j - start_index[0]);
    if (s < sent.size()) latencies.push_back(to_seconds(t1[j] - sent[s]) * 1e6);
  }
  f.cycles = sent.size() - sent0;
  f.p50_us = percentile(periods, 0.50);
  f.p99_us = percentile(periods, 0.99);
  f.max_us = periods.empty() ? 0 : *std::max_element(periods.begin(), periods.end());
  f.min_us = periods.empty() ? 0 : *std::min_element(periods.begin(), periods.end());
  f.latency_p50_us = percentile(latencies, 0.5);
  f.latency_max_us = latencies.empty() ? 0 : *std::max_element(latencies.begin(), latencies.end());
  f.load = double(cell.spy_bits - bits0) / seconds / 1e6;
  f.bits_per_cycle = f.cycles ? double(cell.spy_bits - bits0) / double(f.cycles) : 0;
  f.dropped = cell.master_bus->statistics().tx_dropped - dropped0;
  return f;
}

void print_csp(const char* title, const std::vector<CspFigures>& rows) {
  std::printf("\n%s\n", title);
  std::printf("%8s %9s %9s %9s %9s %11s %11s %8s %10s %8s %8s\n", "rate_Hz", "p50_us", "p99_us", "max_us",
              "min_us", "lat_p50_us", "lat_max_us", "load", "bits/cyc", "missed", "dropped");
  for (const auto& f : rows)
    std::printf("%8.0f %9.1f %9.1f %9.1f %9.1f %11.1f %11.1f %7.1f%% %10.0f %8llu %8llu\n", f.rate_hz, f.p50_us,
                f.p99_us, f.max_us, f.min_us, f.latency_p50_us, f.latency_max_us, f.load * 100, f.bits_per_cycle,
                static_cast<unsigned long long>(f.missed), static_cast<unsigned long long>(f.dropped));
}

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();

  const int axes = 7;
  std::vector<CspFigures> rows;
  double best = 0;
  for (double rate : {250.0, 500.0, 600.0, 700.0, 750.0, 800.0, 900.0, 1000.0}) {
    auto f = run_csp<VirtualClock>(rate, axes, 2s);
    if (!f) {
      std::printf("CSP at %.0f Hz: set-up failed\n", rate);
      continue;
    }
    rows.push_back(*f);
    // Sustained: every axis got a fresh set-point at every SYNC and no frame was dropped.
    // Sustained: every axis got a fresh set-point at every SYNC, no frame was dropped, and the
    // SYNC reached the drives within one period (no queue building up).
    if (f->missed == 0 && f->dropped == 0 && f->load < 1.0 && f->latency_max_us < 1e6 / rate)
      best = std::max(best, rate);
  }
  print_csp("CSP, 7 axes, virtual bus 1 Mbit/s, virtual time (period as each drive sees its SYNC)", rows);
  if (!rows.empty()) {
    const double bits = rows.front().bits_per_cycle;
    std::printf("highest sustained cycle rate: %.0f Hz; each cycle carries about %.0f bits (SYNC, 7 RPDOs of "
                "4 bytes, 7 SYNC TPDOs of 8 bytes, plus timed TPDOs and heartbeats), so 1 Mbit/s caps the cycle "
                "at about %.0f Hz: the bit rate, not the master, is the limit\n",
                best, bits, bits > 0 ? 1e6 / bits : 0.0);
  }
  std::vector<CspFigures> real;
  // Only rates the bus can carry: above them the queues, not the timers, set the figures.
  for (double rate : {250.0, 500.0}) {
    auto f = run_csp<RealClock>(rate, axes, 1s);
    if (f) real.push_back(*f);
  }
  print_csp("CSP, 7 axes, virtual bus 1 Mbit/s, real time on this machine (adds the OS timer jitter)", real);
  return 0;
}
