// A line of two cells, each a cellvisord process of its own, over DDS: the light-machining cell
// hands each milled workpiece over to the inspection cell (cells/line/inspection.json) on the
// handover line/inspection/in. Every workpiece arrives in the inspection cell exactly once, and
// leaves it once: in virtual time; in real time with each supervisor killed (SIGKILL) once at a
// seeded moment and restarted on its journal (both journals say so, read with SQLite); and with
// each cell in a network namespace of its own, the two joined by a veth pair only.
#include <gtest/gtest.h>

#include <unistd.h>

#include <map>
#include <random>
#include <set>

#include "api_harness.hpp"
#include "support/journal_file.hpp"
#include "support/netns.hpp"
#include "support/run.hpp"
#include "support/scratch.hpp"

using namespace apitest;
using cellvisor::server::api::ApiClient;

namespace {

fs::path source(const char* file) { return fs::path(CELLVISOR_SOURCE_DIR) / file; }

// Tests of the project share a DDS domain: each line runs in a partition of its own.
std::string partition() {
  static int n = 0;
  return "line_test_" + std::to_string(::getpid()) + "_" + std::to_string(++n);
}

// The arguments of either cell of the line: the batch, the partition, and for the light-machining
// cell the handover that makes it the line's first cell.
std::vector<std::string> line_args(bool first, const std::string& part, int workpieces,
                                   std::vector<std::string> more) {
  std::vector<std::string> a = {"--param", "workpieces=" + std::to_string(workpieces), "--set",
                                "/dds=" + json{{"partition", part}}.dump()};
  if (first)
    a.insert(a.end(), {"--set", R"(/handovers=[{"place": "fixture.done", "to": "line/inspection/in"}])"});
  a.insert(a.end(), more.begin(), more.end());
  return a;
}

// Every workpiece once: ids as `prefix` + 1..n, each seen once among `ids`.
void expect_each_once(const std::vector<std::string>& ids, const std::string& prefix, int n,
                      const std::string& what) {
  std::map<std::string, int> seen;
  for (const auto& id : ids) ++seen[id];
  EXPECT_EQ(seen.size(), static_cast<std::size_t>(n)) << what;
  for (int wp = 1; wp <= n; ++wp)
    EXPECT_EQ(seen[prefix + std::to_string(wp)], 1) << what << " " << prefix << wp;
}

// How many workpieces the inspection cell has received (its cell.state).
int received(ApiClient& c) { return c.call("cell.state")["handovers"].value("received", 0); }

}  // namespace

TEST(Line, TheLightMachiningCellHandsEveryWorkpieceToTheInspectionCellOnceInVirtualTime) {
  cellvisor::test::Scratch scratch("cellvisor-line");
  const std::string part = partition();
  constexpr int kWorkpieces = 4;
  const fs::path log_a = scratch.dir / "machining.jsonl", log_b = scratch.dir / "inspection.jsonl";
  const std::vector<std::string> each = {"--virtual-time", "--autostart", "--exit-when-complete"};
  auto args = [&](bool first, const fs::path& log) {
    auto more = each;
    more.insert(more.end(), {"--event-log", log.string()});
    return line_args(first, part, kWorkpieces, more);
  };
  // The inspection cell first: it waits for the workpieces, the light-machining cell then hands
  // them over as it finishes them and is complete once all are acknowledged.
  Daemon b(args(false, log_b), true, true, source("cells/line/inspection.json"));
  Daemon a(args(true, log_a), true, true, source("cells/light-machining.json"));
  const auto code_a = a.wait_exit(std::chrono::seconds(120));
  const auto code_b = b.wait_exit(std::chrono::seconds(60));
  ASSERT_EQ(code_a, 0) << a.stderr_text() << "\n" << b.stderr_text();
  ASSERT_EQ(code_b, 0) << b.stderr_text();

  std::vector<std::string> acked, arrived;
  std::set<int> from;
  int inspected = 0;
  bool complete_a = false, complete_b = false;
  for (const auto& e : cellvisor::test::read_json_lines(log_a.string())) {
    if (e["kind"] == "handover.acked") {
      acked.push_back(e["id"]);
      EXPECT_EQ(e["by"], "inspection");
    }
    if (e["kind"] == "state" && e["state"] == "Complete") complete_a = true;
  }
  for (const auto& e : cellvisor::test::read_json_lines(log_b.string())) {
    if (e["kind"] == "handover.received") {
      arrived.push_back(e["id"]);
      EXPECT_EQ(e["from"]["cell"], "light-machining");
      from.insert(e["from"]["workpiece"].get<int>());
      EXPECT_EQ(e["place"], "conveyor.in");
      EXPECT_TRUE(e["data"].contains("cycle_s")) << e.dump();
    }
    if (e["kind"] == "step.complete" && e["transition"] == "inspect") ++inspected;
    if (e["kind"] == "state" && e["state"] == "Complete") complete_b = true;
  }
  EXPECT_TRUE(complete_a);
  EXPECT_TRUE(complete_b);
  expect_each_once(acked, "light-machining/1/", kWorkpieces, "acknowledged");
  expect_each_once(arrived, "light-machining/1/", kWorkpieces, "received");
  EXPECT_EQ(from, (std::set<int>{1, 2, 3, 4}));
  EXPECT_EQ(inspected, kWorkpieces);
}

TEST(Line, FiftyWorkpiecesArriveOnceWhenEachSupervisorIsKilledOnceAtASeededMoment) {
  cellvisor::test::Scratch scratch("cellvisor-line-kill");
  const std::string part = partition();
  constexpr int kWorkpieces = 50;
  const unsigned seed = 20261223;
  std::mt19937 rng(seed);
  // Real time with the devices' durations scaled down, a journal per cell.
  std::vector<std::string> scaled_a = {"--journal", (scratch.dir / "machining.db").string()};
  const std::pair<const char*, double> durations[] = {
      {"/devices/robotA/instructions/pick/duration_s", 0.02},
      {"/devices/robotA/instructions/place/duration_s", 0.02},
      {"/devices/robotA/instructions/shift/duration_s", 0.03},
      {"/devices/robotB/instructions/mill/duration_s", 0.05},
      {"/devices/stage/instructions/move/duration_s", 0.02}};
  for (const auto& [ptr, s] : durations)
    scaled_a.insert(scaled_a.end(), {"--set", std::string(ptr) + "=" + json(s).dump()});
  std::vector<std::string> scaled_b = {
      "--journal", (scratch.dir / "inspection.db").string(), "--set",
      "/devices/conveyor/instructions/carry/duration_s=0.04", "--set",
      "/devices/camera/instructions/inspect/duration_s=0.04"};
  // Each device keeps a log of what it executed, so that after a kill it can say what became
  // of the step it was running.
  auto logs = [&](std::vector<std::string>& args, std::initializer_list<const char*> devices) {
    for (const char* dev : devices)
      args.insert(args.end(), {"--set", std::string("/devices/") + dev + "/log=" +
                                            json((scratch.dir / (std::string(dev) + ".log")).string()).dump()});
  };
  logs(scaled_a, {"robotA", "robotB", "stage"});
  logs(scaled_b, {"conveyor", "camera"});
  const auto args_a = line_args(true, part, kWorkpieces, scaled_a);
  const auto args_b = line_args(false, part, kWorkpieces, scaled_b);
  const fs::path cell_a = source("cells/light-machining.json");
  const fs::path cell_b = source("cells/line/inspection.json");

  auto a = std::make_unique<Daemon>(args_a, true, true, cell_a);
  auto b = std::make_unique<Daemon>(args_b, true, true, cell_b);
  auto op_a = a->client(kOperatorToken);
  auto op_b = b->client(kOperatorToken);
  ASSERT_EQ(wait_state(op_b, {"Idle"}, std::chrono::seconds(30)), "Idle");
  ASSERT_EQ(wait_state(op_a, {"Idle"}, std::chrono::seconds(30)), "Idle");
  op_b.call("cell.command", {{"command", "start"}});
  op_a.call("cell.command", {{"command", "start"}});

  // Killed once each, once the inspection cell has received a seeded number of workpieces: the
  // light-machining cell first, then the inspection cell.
  std::uniform_int_distribution<int> first(3, 15), second(20, 35);
  const int kill_a_at = first(rng), kill_b_at = second(rng);
  auto wait_received = [&](int n) {
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(120);
    while (received(op_b) < n && std::chrono::steady_clock::now() < until)
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    return received(op_b) >= n;
  };
  // A killed cell comes back on its journal, Held, and its operator unholds it.
  auto restart = [&](std::unique_ptr<Daemon>& d, ApiClient& op, const std::vector<std::string>& args,
                     const fs::path& cell, const std::string& name) {
    ::kill(d->pid(), SIGKILL);
    ASSERT_TRUE(d->wait_exit(std::chrono::seconds(30)));
    d = std::make_unique<Daemon>(args, true, true, cell);
    op = d->client(kOperatorToken);
    const std::string s = wait_state(op, {"Held", "Completing", "Complete"}, std::chrono::seconds(60));
    EXPECT_NE(d->stderr_text().find("resuming run 1 of " + name), std::string::npos)
        << d->stderr_text();
    if (s == "Held") op.call("cell.command", {{"command", "unhold"}});
  };
  ASSERT_TRUE(wait_received(kill_a_at)) << b->stderr_text();
  restart(a, op_a, args_a, cell_a, "light-machining");
  ASSERT_TRUE(wait_received(kill_b_at)) << b->stderr_text();
  restart(b, op_b, args_b, cell_b, "inspection");
  std::cout << "killed light-machining at " << kill_a_at << " and inspection at " << kill_b_at
            << " workpieces received (seed " << seed << ")\n";

  ASSERT_EQ(wait_state(op_a, {"Complete", "Aborted"}, std::chrono::seconds(180)), "Complete")
      << op_a.call("cell.state").dump() << "\n" << a->stderr_text();
  ASSERT_EQ(wait_state(op_b, {"Complete", "Aborted"}, std::chrono::seconds(60)), "Complete")
      << op_b.call("cell.state").dump() << "\n" << b->stderr_text();
  EXPECT_EQ(op_b.call("net.marking")["places"]["inspected"], kWorkpieces);
  a.reset();
  b.reset();

  // Both journals: one run each, resumed once, every workpiece handed over, received, inspected
  // and acknowledged exactly once.
  const auto ja = cellvisor::test::read_journal(scratch.dir / "machining.db");
  const auto jb = cellvisor::test::read_journal(scratch.dir / "inspection.db");
  EXPECT_EQ(ja.integrity, "ok");
  EXPECT_EQ(jb.integrity, "ok");
  EXPECT_EQ(ja.runs, 1);
  EXPECT_EQ(jb.runs, 1);
  std::vector<std::string> acked, arrived;
  std::vector<std::string> inspected;
  int resumed_a = 0, resumed_b = 0;
  for (const auto& e : ja.events) {
    if (e.kind == "handover.acked") acked.push_back(e.data["id"]);
    resumed_a += e.kind == "run.resumed";
  }
  std::map<int, std::string> origin;  // the inspection cell's workpiece -> the id it came with
  for (const auto& e : jb.events) {
    if (e.kind == "handover.received") {
      arrived.push_back(e.data["id"]);
      origin[e.data["workpiece"].get<int>()] = e.data["id"];
    }
    if (e.kind == "step.complete" && e.data.value("transition", "") == "inspect")
      inspected.push_back(origin[e.data["workpiece"].get<int>()]);
    resumed_b += e.kind == "run.resumed";
  }
  EXPECT_EQ(resumed_a, 1);
  EXPECT_EQ(resumed_b, 1);
  expect_each_once(arrived, "light-machining/1/", kWorkpieces, "received");
  expect_each_once(inspected, "light-machining/1/", kWorkpieces, "inspected");
  expect_each_once(acked, "light-machining/1/", kWorkpieces, "acknowledged");
}

TEST(Line, TheTwoCellsRunInNetworkNamespacesOfTheirOwnJoinedOnlyByAVethPair) {
  if (::geteuid() != 0) GTEST_SKIP() << "skipped: network namespaces need root (ip netns)";
  cellvisor::test::NamespacePair ns("cvline");
  if (!ns.ok) GTEST_SKIP() << "skipped: network namespaces cannot be made here: " << ns.why;
  cellvisor::test::Scratch scratch("cellvisor-line-netns");
  constexpr int kWorkpieces = 4;
  const std::string part = partition();
  // Each cellvisord in its namespace, without the API (its loopback is the namespace's own).
  auto command = [&](const std::string& netns, bool first, const char* cell, const std::string& name) {
    std::string c = "ip netns exec " + netns + " timeout 120 " + bin("cellvisord").string() + " " +
                    source(cell).string();
    for (const auto& a : line_args(first, part, kWorkpieces,
                                   {"--virtual-time", "--autostart", "--exit-when-complete",
                                    "--no-api", "--event-log", (scratch.dir / (name + ".jsonl")).string()}))
      c += " '" + a + "'";
    return c + " >" + (scratch.dir / (name + ".out")).string() + " 2>" +
           (scratch.dir / (name + ".err")).string();
  };
  const long before = ns.received_by_b();
  const auto r = cellvisor::test::run(
      command(ns.b, false, "cells/line/inspection.json", "inspection") + " & b=$!; " +
          command(ns.a, true, "cells/light-machining.json", "machining") +
          "; a=$?; wait $b; echo $a $?",
      (scratch.dir / "line").string());
  EXPECT_EQ(r.out, "0 0\n") << cellvisor::test::read_file((scratch.dir / "machining.err").string())
                            << cellvisor::test::read_file((scratch.dir / "inspection.err").string());
  EXPECT_GT(ns.received_by_b(), before);
  std::vector<std::string> arrived;
  for (const auto& e : cellvisor::test::read_json_lines((scratch.dir / "inspection.jsonl").string()))
    if (e["kind"] == "handover.received") arrived.push_back(e["id"]);
  expect_each_once(arrived, "light-machining/1/", kWorkpieces, "received across the veth");
}
