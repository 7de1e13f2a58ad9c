// Transition firings per second of the engine (PetriNet: next_enabled() then fire(), as the
// supervisor's dispatch loop does, conflicts resolved by priority) against an anchor: a plain
// worklist token game over flat arrays, written here and knowing nothing of the engine (no
// priorities, no tasks, no capacities; a FIFO of transitions that may be enabled). Both run on
// the same nets of 10,000 places and 10,000 transitions, interleaved round by round in one
// process, and the table gives the median of the rounds and the ratio. It prints, it never
// asserts a time.
#include <algorithm>
#include <cellvisor/petri/net.hpp>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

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

// The anchor: a textbook worklist token game.
class Worklist {
 public:
  explicit Worklist(const Net& net) {
    const std::size_t nt = net.transition_count();
    in_begin_.push_back(0);
    out_begin_.push_back(0);
    std::vector<std::vector<std::uint32_t>> consumers(net.place_count());
    for (TransitionId t = 0; t < nt; ++t) {
      for (const Arc& a : net.transition(t).in) {
        in_.push_back(a);
        consumers[a.place].push_back(t);
      }
      for (const Arc& a : net.transition(t).out) out_.push_back(a);
      in_begin_.push_back(static_cast<std::uint32_t>(in_.size()));
      out_begin_.push_back(static_cast<std::uint32_t>(out_.size()));
    }
    cons_begin_.push_back(0);
    for (const auto& c : consumers) {
      cons_.insert(cons_.end(), c.begin(), c.end());
      cons_begin_.push_back(static_cast<std::uint32_t>(cons_.size()));
    }
    marking_ = net.initial_marking();
    queued_.assign(nt, 0);
    queue_.assign(nt, 0);
    for (TransitionId t = 0; t < nt; ++t) {
      if (enabled(t)) push(t);
    }
  }

  // Fires until `n` firings are done; returns false if the net dies first.
  bool run(std::uint64_t n) {
    while (n > 0) {
      if (size_ == 0) return false;
      const std::uint32_t t = queue_[head_];
      head_ = head_ + 1 == queue_.size() ? 0 : head_ + 1;
      --size_;
      queued_[t] = 0;
      if (!enabled(t)) continue;
      for (std::uint32_t i = in_begin_[t]; i < in_begin_[t + 1]; ++i)
        marking_[in_[i].place] -= in_[i].weight;
      for (std::uint32_t i = out_begin_[t]; i < out_begin_[t + 1]; ++i)
        marking_[out_[i].place] += out_[i].weight;
      for (std::uint32_t i = out_begin_[t]; i < out_begin_[t + 1]; ++i) {
        const PlaceId p = out_[i].place;
        for (std::uint32_t k = cons_begin_[p]; k < cons_begin_[p + 1]; ++k) {
          if (!queued_[cons_[k]] && enabled(cons_[k])) push(cons_[k]);
        }
      }
      if (!queued_[t] && enabled(t)) push(t);
      --n;
    }
    return true;
  }
  std::uint64_t checksum() const {
    std::uint64_t s = 0;
    for (Tokens m : marking_) s += m;
    return s;
  }

 private:
  bool enabled(std::uint32_t t) const {
    for (std::uint32_t i = in_begin_[t]; i < in_begin_[t + 1]; ++i) {
      if (marking_[in_[i].place] < in_[i].weight) return false;
    }
    return true;
  }
  void push(std::uint32_t t) {
    std::size_t tail = head_ + size_;
    if (tail >= queue_.size()) tail -= queue_.size();
    queue_[tail] = t;
    ++size_;
    queued_[t] = 1;
  }

  std::vector<Arc> in_;
  std::vector<Arc> out_;
  std::vector<std::uint32_t> in_begin_;
  std::vector<std::uint32_t> out_begin_;
  std::vector<std::uint32_t> cons_;
  std::vector<std::uint32_t> cons_begin_;
  Marking marking_;
  std::vector<char> queued_;
  std::vector<std::uint32_t> queue_;
  std::size_t head_ = 0;
  std::size_t size_ = 0;
};

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

struct Row {
  std::string net;
  double engine = 0;  // million firings per second
  double anchor = 0;
};

Row measure(const std::string& label, const Net& net, bool tasks, std::uint64_t firings,
            int rounds) {
  PetriNet pn(net);
  Worklist wl(net);
  std::vector<double> engine;
  std::vector<double> anchor;
  for (int r = 0; r < rounds; ++r) {
    auto t0 = std::chrono::steady_clock::now();
    if (tasks) {
      for (std::uint64_t i = 0; i < firings; ++i) {
        const auto t = pn.next_enabled(true);
        pn.start(*t);
        pn.complete(*t);
      }
    } else {
      for (std::uint64_t i = 0; i < firings; ++i) pn.fire(*pn.next_enabled());
    }
    engine.push_back(static_cast<double>(firings) / seconds_since(t0) / 1e6);
    t0 = std::chrono::steady_clock::now();
    if (!wl.run(firings)) {
      std::fprintf(stderr, "the anchor's net died\n");
      std::exit(1);
    }
    anchor.push_back(static_cast<double>(firings) / seconds_since(t0) / 1e6);
  }
  // Both keep the token count of the net (a check that neither loop did nothing).
  std::uint64_t tokens = 0;
  for (Tokens m : pn.marking()) tokens += m;
  if (tokens != wl.checksum()) {
    std::fprintf(stderr, "%s: the engine holds %llu tokens, the anchor %llu\n", label.c_str(),
                 static_cast<unsigned long long>(tokens),
                 static_cast<unsigned long long>(wl.checksum()));
    std::exit(1);
  }
  return {label, median(engine), median(anchor)};
}

double load_average() {
  double l = -1;
  if (std::FILE* f = std::fopen("/proc/loadavg", "r")) {
    if (std::fscanf(f, "%lf", &l) != 1) l = -1;
    std::fclose(f);
  }
  return l;
}

}  // namespace

int main(int argc, char** argv) {
  const std::uint64_t firings = argc > 1 ? std::strtoull(argv[1], nullptr, 10) : 2'000'000;
  const int rounds = argc > 2 ? std::atoi(argv[2]) : 7;
  std::printf(
      "engine firings/s vs a plain worklist token game, 10,000 places and transitions, "
      "median of %d interleaved rounds of %llu firings; load average %.2f\n",
      rounds, static_cast<unsigned long long>(firings), load_average());
  std::printf("%-34s %14s %14s %8s\n", "net", "engine M/s", "worklist M/s", "ratio");
  const Row rows[] = {
      measure("1 cycle of 10000, 3 tokens", make_cycles(1, 10000, 3, false), false, firings,
              rounds),
      measure("100 cycles of 100, 3 tokens each", make_cycles(100, 100, 3, false), false, firings,
              rounds),
      measure("5000 cycles of 2, 3 tokens each", make_cycles(5000, 2, 3, false), false, firings,
              rounds),
      measure("100 cycles, tasks (start+complete)", make_cycles(100, 100, 3, true), true, firings,
              rounds),
  };
  for (const Row& r : rows) {
    std::printf("%-34s %14.1f %14.1f %7.2fx\n", r.net.c_str(), r.engine, r.anchor,
                r.anchor / r.engine);
  }
  std::printf("(ratio: how many times faster the worklist loop is; load average now %.2f)\n",
              load_average());
  return 0;
}
