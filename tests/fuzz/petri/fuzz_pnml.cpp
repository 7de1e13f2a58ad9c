// Fuzz target: the PNML reader, and what a net it accepts goes through next. Whatever it reads
// must write back to a document that reads to the same net; the analysis under a small budget
// and a few steps of the engine must finish without a crash or an exception other than
// NetError (a refused firing, e.g. past 4294967295 tokens).
#include <cellvisor/petri/analysis.hpp>
#include <cellvisor/petri/net.hpp>
#include <cellvisor/petri/pnml.hpp>
#include <cstdint>
#include <cstdlib>
#include <string_view>

using namespace cellvisor::petri;

namespace {

bool same_arcs(const std::vector<Arc>& a, const std::vector<Arc>& b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i) {
    if (a[i].place != b[i].place || a[i].weight != b[i].weight) return false;
  }
  return true;
}

bool same_net(const Net& a, const Net& b) {
  if (a.place_count() != b.place_count() || a.transition_count() != b.transition_count())
    return false;
  for (PlaceId p = 0; p < a.place_count(); ++p) {
    const Place& x = a.place(p);
    const Place& y = b.place(p);
    if (x.name != y.name || x.initial != y.initial || x.capacity != y.capacity ||
        x.resource != y.resource) {
      return false;
    }
  }
  for (TransitionId t = 0; t < a.transition_count(); ++t) {
    const Transition& x = a.transition(t);
    const Transition& y = b.transition(t);
    if (x.name != y.name || x.priority != y.priority || x.task != y.task ||
        !same_arcs(x.in, y.in) || !same_arcs(x.out, y.out) || !same_arcs(x.inhibit, y.inhibit) ||
        !same_arcs(x.fail_out, y.fail_out)) {
      return false;
    }
  }
  return true;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  Net net;
  try {
    net = read_pnml(text);
  } catch (const PnmlError&) {
    return 0;
  }
  if (!same_net(read_pnml(write_pnml(net)), net)) std::abort();

  AnalysisOptions opt;
  opt.max_states = 200;
  opt.max_seconds = 0.5;
  opt.max_memory_bytes = std::size_t{16} << 20;
  opt.max_invariant_rows = 200;
  opt.max_siphon_steps = 2000;
  opt.symmetry = size % 2 == 0;
  opt.reduction = size % 3 == 0;
  (void)analyze(net, opt).to_text();

  PetriNet pn(net);
  for (int step = 0; step < 64; ++step) {
    const auto t = pn.next_enabled();
    if (!t) break;
    try {
      if (net.transition(*t).task) {
        pn.start(*t);
        if (step % 3 == 0) {
          pn.fail(*t);
        } else {
          pn.complete(*t);
        }
      } else {
        pn.fire(*t);
      }
    } catch (const NetError&) {
      break;  // a count would pass 32 bits: refused, the marking unchanged
    }
  }
  return 0;
}
