// Time and memory per stated property on the light-machining cell (cells/light-machining.json)
// at 10, 100 and 1000 workpieces, each property decided alone on its own graph, and the time to
// answer the contest models' whole property files (tests/server/petri/mcc). Peak resident memory
// is the process's (getrusage), so it only grows from one line to the next.
#include <sys/resource.h>

#include <cellvisor/petri/mcc.hpp>
#include <cellvisor/petri/pnml.hpp>
#include <cellvisor/petri/property.hpp>
#include <cellvisor/server/cell.hpp>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>

using namespace cellvisor;

namespace {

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

}  // namespace

int main(int argc, char** argv) {
  const std::string src = CELLVISOR_SOURCE_DIR;
  const long max_pieces = argc > 1 ? std::atol(argv[1]) : 1000;
  std::printf("load average %.1f\n\n", load_average());
  std::printf("%-12s %-26s %-9s %10s %10s %12s\n", "workpieces", "property", "verdict", "states",
              "ms", "peak RSS MiB");
  for (long n : {10L, 100L, 1000L}) {
    if (n > max_pieces) break;
    const server::Cell c =
        server::load_cell(src + "/cells/light-machining.json", {{"workpieces", n}});
    petri::AnalysisOptions o;
    o.max_seconds = 600;
    for (const auto& p : c.properties) {
      const double t0 = now_s();
      const auto a = petri::check_properties(c.net, {p.formula}, o).at(0);
      const double dt = now_s() - t0;
      std::printf("%-12ld %-26s %-9s %10zu %10.2f %12.1f\n", n, p.name.c_str(),
                  std::string(petri::to_string(a.answer.verdict)).c_str(), a.states, dt * 1e3,
                  static_cast<double>(peak_rss_kib()) / 1024.0);
    }
  }
  std::printf("\n%-24s %-26s %9s %10s\n", "model", "file", "formulas", "ms");
  for (const char* model : {"FMS-PT-00002", "Philosophers-PT-000005"}) {
    const std::string dir = src + "/tests/server/petri/mcc/" + model + "/";
    const petri::Net net = petri::read_pnml_file(dir + "model.pnml");
    for (const char* file : {"ReachabilityCardinality", "ReachabilityFireability", "CTLCardinality",
                             "CTLFireability", "UpperBounds"}) {
      const double t0 = now_s();
      const auto props = petri::read_mcc_properties_file(net, dir + file + ".xml");
      const auto lines = petri::mcc_answers(net, props);
      std::printf("%-24s %-26s %9zu %10.2f\n", model, file, lines.size(), (now_s() - t0) * 1e3);
    }
  }
  return 0;
}
