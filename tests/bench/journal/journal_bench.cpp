// Appends step events to a fresh journal file, as the supervisor does (one transaction each),
// and prints events per second with --journal-sync normal and full, then how long a filtered
// query over the run takes.
//   bench_journal [EVENTS] [DIR]     (default 100000 events, in the temporary directory)
#include <cellvisor/server/journal.hpp>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>

using namespace cellvisor;
using namespace cellvisor::server;
namespace fs = std::filesystem;

namespace {

Event step_event(std::uint64_t seq) {
  static const char* devices[] = {"robotA", "robotB", "stage"};
  const bool start = seq % 2 == 1;
  Json d = {{"device", devices[seq / 2 % 3]},
            {"instruction", "pick"},
            {"id", seq / 2},
            {"transition", "A_pick_raw"},
            {"workpiece", seq / 18 + 1}};
  if (!start) {
    d["duration"] = 2.5;
    d["result"] = {{"at", "fixture.slot1"}};
  }
  return {seq, TimePoint(from_seconds(0.25 * static_cast<double>(seq))),
          start ? "step.start" : "step.complete", d};
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

fs::path fresh(const fs::path& dir, const char* name) {
  const fs::path p = dir / name;
  for (const char* suffix : {"", "-wal", "-shm"}) fs::remove(p.string() + suffix);
  return p;
}

}  // namespace

int main(int argc, char** argv) {
  const std::uint64_t events = argc > 1 ? std::strtoull(argv[1], nullptr, 10) : 100000;
  const fs::path dir = argc > 2 ? fs::path(argv[2]) : fs::temp_directory_path();
  std::printf("journal appends, one transaction per event, in %s\n", dir.c_str());
  for (auto sync : {JournalSync::normal, JournalSync::full}) {
    // An fsync per event is slow on most disks: a smaller sample says as much.
    const std::uint64_t n =
        sync == JournalSync::full ? std::max<std::uint64_t>(events / 50, 100) : events;
    const fs::path file = fresh(dir, "bench_journal.db");
    double s = 0, cpu = 0;
    {
      Journal j(file, {sync});
      j.begin_run("bench", "bench.json", "bench");
      const auto t0 = std::chrono::steady_clock::now();
      const std::clock_t c0 = std::clock();
      for (std::uint64_t seq = 1; seq <= n; ++seq) j.append(step_event(seq));
      s = seconds_since(t0);
      cpu = static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
      if (sync == JournalSync::normal) {
        JournalQuery q;
        q.devices = {"robotB"};
        q.kinds = {"step.complete"};
        q.since = n / 2;
        q.limit = JournalQuery::kMaxLimit;
        const auto t1 = std::chrono::steady_clock::now();
        const auto page = j.query(q);
        std::printf(
            "  query devices=[robotB] kinds=[step.complete] since=%llu: %zu events in %.2f ms\n",
            static_cast<unsigned long long>(q.since), page.events.size(), 1e3 * seconds_since(t1));
      }
    }  // closing checkpoints the WAL into the file
    // CPU time beside wall time: on a busy machine the wall figure mostly measures the others.
    std::printf(
        "  synchronous %-6s %7llu events  %7.3f s  %8.0f events/s  %7.1f us/event (cpu %5.1f us)  "
        "%4.0f bytes/event on disk\n",
        sync == JournalSync::full ? "full" : "normal", static_cast<unsigned long long>(n), s,
        static_cast<double>(n) / s, 1e6 * s / static_cast<double>(n),
        1e6 * cpu / static_cast<double>(n),
        static_cast<double>(fs::file_size(file)) / static_cast<double>(n));
  }
  fresh(dir, "bench_journal.db");
  return 0;
}
