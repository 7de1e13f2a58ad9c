// Time and memory per stated property on the light-machining cell (cells/light-machining.json)
// at 10, 100 and 1000 workpieces, each property decided alone on its own graph, with the
// question-guided stubborn sets (where they apply: AG and EF of a state predicate), with the
// symmetries that fix the places it reads (AG and EF of a predicate over token counts) and
// without any reduction, and the time to answer the contest models' whole property files with
// and without reductions (tests/server/petri/mcc). Peak resident memory
// is the process's (getrusage), so it only grows from one line to the next.
#include <sys/resource.h>

#include <cellvisor/petri/mcc.hpp>
#include <cellvisor/petri/pnml.hpp>
#include <cellvisor/petri/property.hpp>
#include <cellvisor/server/cell.hpp>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <nlohmann/json.hpp>
#include <string>

using namespace cellvisor;

namespace {

// Each property decided three ways: with the question-guided stubborn sets, with the
// symmetries that fix the places it reads, and on the full graph.
enum class Reduction { stubborn, symmetry, none };
constexpr Reduction kReductions[] = {Reduction::stubborn, Reduction::symmetry, Reduction::none};

petri::AnalysisOptions options(Reduction r) {
  petri::AnalysisOptions o;
  o.property_reduction = r == Reduction::stubborn;
  o.property_symmetry = r == Reduction::symmetry;
  return o;
}

// Which reduction decided the answer.
const char* used(const petri::PropertyAnswer& a) {
  if (a.answer.method.find("stubborn") != std::string::npos) return "stubborn";
  if (a.answer.method.find("symmetry") != std::string::npos) return "symmetry";
  return "none";
}

double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

long peak_rss_kib() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss;
}

double load_average() {
  double l[1] = {0};
  return getloadavg(l, 1) == 1 ? l[0] : 0;
}

// `n` stations that each start and finish a part on their own, beside a three-step chain that
// can mark `bad`: 2^n * 4 markings in all, most of them interleavings the question-guided
// reduction never visits.
petri::Net stations_and_a_chain(int n) {
  petri::Net net;
  for (int i = 0; i < n; ++i) {
    const auto idle = net.add_place({"idle" + std::to_string(i), 1, {}, false});
    const auto busy = net.add_place({"busy" + std::to_string(i), 0, {}, false});
    net.add_transition(
        {"start" + std::to_string(i), {{idle, 1}}, {{busy, 1}}, {}, {}, 0, false, {}});
    net.add_transition({"end" + std::to_string(i), {{busy, 1}}, {{idle, 1}}, {}, {}, 0, false, {}});
  }
  petri::PlaceId at = net.add_place({"c0", 1, {}, false});
  for (int i = 1; i <= 3; ++i) {
    const auto next = net.add_place({i == 3 ? "bad" : "c" + std::to_string(i), 0, {}, false});
    net.add_transition({"step" + std::to_string(i), {{at, 1}}, {{next, 1}}, {}, {}, 0, false, {}});
    at = next;
  }
  return net;
}

}  // namespace

int main(int argc, char** argv) {
  const std::string src = CELLVISOR_SOURCE_DIR;
  const long max_pieces = argc > 1 ? std::atol(argv[1]) : 1000;
  std::printf("load average %.1f\n\n", load_average());
  std::printf("%-12s %-26s %-10s %-9s %10s %10s %12s\n", "workpieces", "property", "reduction",
              "verdict", "states", "ms", "peak RSS MiB");
  for (long n : {10L, 100L, 1000L}) {
    if (n > max_pieces) break;
    const server::Cell c =
        server::load_cell(src + "/cells/light-machining.json", {{"workpieces", n}});
    for (const auto& p : c.properties) {
      for (const Reduction r : kReductions) {
        petri::AnalysisOptions o = options(r);
        o.max_seconds = 600;
        const double t0 = now_s();
        const auto a = petri::check_properties(c.net, {p.formula}, o).at(0);
        const double dt = now_s() - t0;
        std::printf("%-12ld %-26s %-10s %-9s %10zu %10.2f %12.1f\n", n, p.name.c_str(),
                    used(a),
                    std::string(petri::to_string(a.answer.verdict)).c_str(), a.states, dt * 1e3,
                    static_cast<double>(peak_rss_kib()) / 1024.0);
      }
    }
  }
  std::printf("\n%-24s %-34s %-10s %-9s %10s %10s\n", "net", "property", "reduction", "verdict",
              "states", "ms");
  for (int n : {8, 14}) {
    const petri::Net net = stations_and_a_chain(n);
    const std::string name = std::to_string(n) + " stations + chain";
    const std::pair<const char*, nlohmann::json> props[] = {
        {"invariant bad == 0", {{"invariant", {{"==", {"bad", 0}}}}}},
        {"invariant busy0 + busy1 <= 2",
         {{"invariant", {{"<=", {nlohmann::json{{"sum", {"busy0", "busy1"}}}, 2}}}}}}};
    for (const auto& [label, j] : props) {
      for (const Reduction r : kReductions) {
        const petri::AnalysisOptions o = options(r);
        const double t0 = now_s();
        const auto a = petri::check_properties(net, {petri::parse_formula(net, j, "")}, o).at(0);
        std::printf("%-24s %-34s %-10s %-9s %10zu %10.2f\n", name.c_str(), label, used(a),
                    std::string(petri::to_string(a.answer.verdict)).c_str(), a.states,
                    (now_s() - t0) * 1e3);
      }
    }
  }
  std::printf("\n%-24s %-26s %9s %14s %10s\n", "model", "file", "formulas", "ms reduced",
              "ms full");
  for (const char* model : {"FMS-PT-00002", "Philosophers-PT-000005"}) {
    const std::string dir = src + "/tests/server/petri/mcc/" + model + "/";
    const petri::Net net = petri::read_pnml_file(dir + "model.pnml");
    for (const char* file : {"ReachabilityCardinality", "ReachabilityFireability", "CTLCardinality",
                             "CTLFireability", "UpperBounds"}) {
      const auto props = petri::read_mcc_properties_file(net, dir + file + ".xml");
      double ms[2] = {0, 0};
      std::size_t count = 0;
      for (const bool reduce : {true, false}) {
        petri::AnalysisOptions o;
        o.property_reduction = o.property_symmetry = reduce;
        const double t0 = now_s();
        count = petri::mcc_answers(net, props, o).size();
        ms[reduce ? 0 : 1] = (now_s() - t0) * 1e3;
      }
      std::printf("%-24s %-26s %9zu %14.2f %10.2f\n", model, file, count, ms[0], ms[1]);
    }
  }
  return 0;
}
