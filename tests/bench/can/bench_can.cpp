// Virtual-bus figures: how many frames per second the in-process wire moves (with and without
// the bit-rate model), and what 7 CSP axes with one RPDO and one TPDO each plus SYNC cost on
// a 1 Mbit/s bus: the load at 1 kHz and the highest cycle rate that fits.
#include <benchmark/benchmark.h>

#include <boost/asio/io_context.hpp>
#include <cellvisor/can/bus.hpp>
#include <cellvisor/clocks.hpp>
#include <cmath>
#include <cstdio>

using namespace cellvisor;
using namespace cellvisor::can;

namespace {

void settle(boost::asio::io_context& io, VirtualClock& clock) {
  while (true) {
    io.restart();
    while (io.poll() > 0) {
    }
    if (!clock.advance()) break;
  }
}

void throughput(benchmark::State& state, std::uint32_t bitrate) {
  boost::asio::io_context io;
  VirtualClock clock;
  BusOptions o;
  o.bitrate = bitrate;
  o.tx_queue_length = 1u << 20;
  const std::string name = "virtual:bench" + std::to_string(bitrate);
  auto tx = open_bus(name, io.get_executor(), clock, o);
  auto rx = open_bus(name, io.get_executor(), clock, o);
  std::uint64_t received = 0;
  rx->on_receive([&](const Frame&) { ++received; });
  const Frame f = parse_frame("181#0011223344556677");
  const auto batch = static_cast<std::size_t>(state.range(0));
  for (auto _ : state) {
    for (std::size_t i = 0; i < batch; ++i) tx->send(f);
    settle(io, clock);
  }
  if (received != batch * state.iterations()) state.SkipWithError("frames lost");
  state.SetItemsProcessed(static_cast<std::int64_t>(received));
  state.counters["frames/s"] = benchmark::Counter(static_cast<double>(received), benchmark::Counter::kIsRate);
}

void BM_VirtualBus_NoTimingModel(benchmark::State& s) { throughput(s, 0); }
void BM_VirtualBus_TimingModel1M(benchmark::State& s) { throughput(s, 1'000'000); }
BENCHMARK(BM_VirtualBus_NoTimingModel)->Arg(1000);
BENCHMARK(BM_VirtualBus_TimingModel1M)->Arg(1000);

struct CycleResult {
  double load = 0;            // what the bus model reports over the last second
  double busiest_cycle_us = 0;  // SYNC start to the last frame of that cycle
  std::uint64_t cycles = 0;
  std::uint64_t late_cycles = 0;  // cycles whose traffic was still on the wire at the next SYNC
  std::uint64_t dropped = 0;
  std::uint32_t bits_per_cycle = 0;
};

// A master sends SYNC and one 6-byte RPDO (controlword + target position) to each of `axes`
// drives every period; each drive answers SYNC with a 6-byte TPDO (statusword + position).
CycleResult simulate_cycles(int axes, Duration period, Duration length, BitStuffing stuffing) {
  boost::asio::io_context io;
  VirtualClock clock;
  BusOptions o;
  o.stuffing = stuffing;
  const std::string name = "virtual:csp" + std::to_string(period.count()) + std::to_string(static_cast<int>(stuffing));
  auto master = open_bus(name, io.get_executor(), clock, o);
  std::vector<std::unique_ptr<Bus>> drives;
  CycleResult r;
  TimePoint cycle_start{};
  TimePoint last_frame{};
  std::uint64_t seen_this_cycle = 0;
  const auto per_cycle = static_cast<std::uint64_t>(1 + 2 * axes);
  auto observe = [&](const Frame&) {
    last_frame = clock.now();
    ++seen_this_cycle;
  };
  auto observer = open_bus(name, io.get_executor(), clock, o);
  observer->on_receive(observe);
  for (int n = 1; n <= axes; ++n) {
    auto d = open_bus(name, io.get_executor(), clock, o);
    Bus* self = d.get();
    std::int32_t position = 1000 * n;
    d->on_receive([self, n, position](const Frame& f) mutable {
      if (f.id != 0x080) return;
      position += 37;
      const auto p = static_cast<std::uint32_t>(position);
      self->send(make_frame(0x180 + static_cast<std::uint32_t>(n),
                            {0x37, 0x12, static_cast<std::uint8_t>(p), static_cast<std::uint8_t>(p >> 8),
                             static_cast<std::uint8_t>(p >> 16), static_cast<std::uint8_t>(p >> 24)}));
    });
    drives.push_back(std::move(d));
  }
  Timer tick(clock, io.get_executor());
  const TimePoint end = clock.now() + length;
  std::int32_t target = 0;
  std::function<void()> cycle = [&] {
    if (r.cycles > 0) {
      if (seen_this_cycle < per_cycle) ++r.late_cycles;
      r.busiest_cycle_us = std::max(r.busiest_cycle_us, std::chrono::duration<double, std::micro>(last_frame - cycle_start).count());
    }
    if (clock.now() >= end) return;
    cycle_start = clock.now();
    seen_this_cycle = 0;
    ++r.cycles;
    master->send(make_frame(0x080, {}));
    target += 41;
    for (int n = 1; n <= axes; ++n) {
      const auto t = static_cast<std::uint32_t>(target + n);
      master->send(make_frame(0x200 + static_cast<std::uint32_t>(n),
                              {0x0F, 0x00, static_cast<std::uint8_t>(t), static_cast<std::uint8_t>(t >> 8),
                               static_cast<std::uint8_t>(t >> 16), static_cast<std::uint8_t>(t >> 24)}));
    }
    tick.start_after(period, cycle);
  };
  cycle();
  settle(io, clock);
  r.load = observer->statistics().load;
  r.dropped = master->statistics().tx_dropped;
  for (const auto& d : drives) r.dropped += d->statistics().tx_dropped;
  r.bits_per_cycle = frame_bits(make_frame(0x080, {}), stuffing);
  for (int n = 1; n <= axes; ++n)
    r.bits_per_cycle += frame_bits(make_frame(0x200 + static_cast<std::uint32_t>(n), {0x0F, 0, 0x29, 0, 0, 0}), stuffing) +
                        frame_bits(make_frame(0x180 + static_cast<std::uint32_t>(n), {0x37, 0x12, 0x10, 0x27, 0, 0}), stuffing);
  return r;
}

void report_csp_load() {
  std::printf("\n7 axes, CSP: SYNC + one 6-byte RPDO + one 6-byte TPDO per axis per cycle, 1 Mbit/s virtual bus\n");
  for (auto stuffing : {BitStuffing::exact, BitStuffing::worst_case}) {
    const char* mode = stuffing == BitStuffing::exact ? "exact stuffing" : "worst-case stuffing";
    const auto at_1k = simulate_cycles(7, std::chrono::microseconds(1000), std::chrono::seconds(1), stuffing);
    std::printf("  %-20s bits per cycle %u -> offered load at 1 kHz %.0f%%; measured %.0f%%, %llu of %llu cycles late, %llu frames dropped\n",
                mode, at_1k.bits_per_cycle, at_1k.bits_per_cycle / 10.0, 100.0 * at_1k.load,
                static_cast<unsigned long long>(at_1k.late_cycles), static_cast<unsigned long long>(at_1k.cycles),
                static_cast<unsigned long long>(at_1k.dropped));
    // The shortest whole-microsecond period at which no cycle runs into the next.
    long lo = 500, hi = 4000;
    while (lo < hi) {
      const long mid = (lo + hi) / 2;
      const auto r = simulate_cycles(7, std::chrono::microseconds(mid), std::chrono::milliseconds(500), stuffing);
      if (r.late_cycles == 0 && r.dropped == 0 && r.busiest_cycle_us <= static_cast<double>(mid))
        hi = mid;
      else
        lo = mid + 1;
    }
    const auto fit = simulate_cycles(7, std::chrono::microseconds(lo), std::chrono::seconds(1), stuffing);
    std::printf("  %-20s highest cycle rate that fits: %.0f Hz (period %ld us, busiest cycle %.0f us, load %.0f%%)\n",
                mode, 1e6 / static_cast<double>(lo), lo, fit.busiest_cycle_us, 100.0 * fit.load);
  }
  int fitting = 0;
  for (int axes = 1; axes <= 7; ++axes) {
    const auto r = simulate_cycles(axes, std::chrono::microseconds(1000), std::chrono::seconds(1), BitStuffing::exact);
    const bool fits = r.late_cycles == 0 && r.dropped == 0;
    if (fits) fitting = axes;
    std::printf("  %d axes at 1 kHz: %u bits per cycle, measured load %.0f%%, %s\n", axes, r.bits_per_cycle,
                100.0 * r.load, fits ? "fits" : "does not fit");
  }
  std::printf("  what limits it: the bits on the wire (1 + 2n frames a cycle, about 100 bits per PDO with stuffing);\n"
              "  %d axes fit at 1 kHz; 7 axes need a longer period, fewer PDO bytes, PDOs on every other SYNC,\n"
              "  or the faster data phase of CAN FD.\n\n", fitting);
}

}  // namespace

int main(int argc, char** argv) {
  report_csp_load();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
