// Transition firings per second of the engine on nets of 10,000 places and 10,000
// transitions, picking next_enabled() and firing it, as the supervisor's dispatch loop does.
#include <benchmark/benchmark.h>

#include <cellvisor/petri/net.hpp>
#include <string>

using namespace cellvisor::petri;

namespace {

// `cycles` token-passing cycles of `length` places each; every cycle holds `tokens` tokens.
Net make_cycles(std::uint32_t cycles, std::uint32_t length, std::uint32_t tokens, bool tasks) {
  Net net;
  for (std::uint32_t c = 0; c < cycles; ++c) {
    for (std::uint32_t i = 0; i < length; ++i) {
      Place p;
      p.name = "c" + std::to_string(c) + ".p" + std::to_string(i);
      p.initial = i < tokens ? 1 : 0;
      net.add_place(std::move(p));
    }
  }
  for (std::uint32_t c = 0; c < cycles; ++c) {
    for (std::uint32_t i = 0; i < length; ++i) {
      Transition t;
      t.name = "c" + std::to_string(c) + ".t" + std::to_string(i);
      t.in = {{c * length + i, 1}};
      t.out = {{c * length + (i + 1) % length, 1}};
      t.priority = static_cast<int>(i % 4);
      t.task = tasks;
      net.add_transition(std::move(t));
    }
  }
  return net;
}

void BM_FireCycles(benchmark::State& state) {
  const auto cycles = static_cast<std::uint32_t>(state.range(0));
  const Net net = make_cycles(cycles, 10000 / cycles, 3, false);
  PetriNet pn(net);
  for (auto _ : state) {
    const auto t = pn.next_enabled();
    pn.fire(*t);
  }
  state.SetItemsProcessed(state.iterations());
  state.counters["places"] = static_cast<double>(net.place_count());
  state.counters["transitions"] = static_cast<double>(net.transition_count());
}
BENCHMARK(BM_FireCycles)->Arg(1)->Arg(100)->Arg(5000);

void BM_StartCompleteCycles(benchmark::State& state) {
  const Net net = make_cycles(100, 100, 3, true);
  PetriNet pn(net);
  for (auto _ : state) {
    const auto t = pn.next_enabled(true);
    pn.start(*t);
    pn.complete(*t);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_StartCompleteCycles);

}  // namespace

BENCHMARK_MAIN();
