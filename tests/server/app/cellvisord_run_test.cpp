// cellvisord as a separate process on cells/light-machining.json in virtual time: it runs to
// Complete with the precedence of the paper's Table 2, holds on an injected failure with the
// step named, validates with --check, and refuses bad cells and arguments with one clear line.
#include <gtest/gtest.h>

#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "support/run.hpp"
#include "support/steps.hpp"

using nlohmann::json;
using cellvisor::test::run;

namespace {

// Port 0: tests run in parallel, each daemon's API on a port of its own.
const std::string kDaemon = std::string(CELLVISOR_BINARY_DIR) + "/bin/cellvisord --listen 127.0.0.1:0";
const std::string kCell = std::string(CELLVISOR_SOURCE_DIR) + "/cells/light-machining.json";

std::string scratch(const std::string& name) { return ::testing::TempDir() + "/cellvisord_" + name; }

using cellvisor::test::Span;
using cellvisor::test::spans_of;

}  // namespace

TEST(Cellvisord, RunsTheLightMachiningCellToCompleteInTable2Order) {
  const std::string log = scratch("events.jsonl"), summary = scratch("summary.json");
  std::remove(log.c_str());
  auto r = run(kDaemon + " " + kCell + " --virtual-time --autostart --exit-when-complete --param workpieces=3" +
                   " --event-log " + log + " --summary-json " + summary,
               scratch("run"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto events = cellvisor::test::read_json_lines(log);
  ASSERT_FALSE(events.empty());
  for (std::size_t i = 1; i < events.size(); ++i) ASSERT_EQ(events[i]["seq"], events[i - 1]["seq"].get<int>() + 1);

  // Table 2: steps 1-4 and 6-9 of a workpiece follow each other; step 5 (Robot A shifting the
  // unprocessed workpieces) starts after step 2 and runs while Robot B mills (steps 4 to 6).
  const std::vector<std::string> order = {"A_pick_raw", "A_place_stage", "S_to_B", "B_mill",
                                          "B_finish", "S_to_A", "A_pick_done", "A_place_fixture"};
  const auto spans = spans_of(events);
  ASSERT_EQ(spans.size(), 3u);
  bool shift_overlaps_milling = false;
  ASSERT_NO_FATAL_FAILURE(cellvisor::test::expect_in_order(spans, order));
  // The shift after placing workpiece k on the stage is labelled with the next workpiece.
  const auto& first = spans.at(1);
  for (const auto& [wp, s] : spans) {
    if (!s.contains("A_shift")) continue;
    const Span& shift = s.at("A_shift");
    for (const auto& [wp2, s2] : spans)
      if (s2.contains("B_mill") && shift.start < s2.at("B_finish").end && shift.end > s2.at("B_mill").start)
        shift_overlaps_milling = true;
  }
  EXPECT_TRUE(shift_overlaps_milling);
  EXPECT_GE(spans.at(2).at("A_pick_raw").start, first.at("A_place_fixture").end);

  // Resources: Robot A, Robot B and the stage never run two steps at once.
  std::map<std::string, int> running;
  for (const auto& e : events) {
    if (!e.contains("device")) continue;
    const std::string d = e["device"];
    if (e["kind"] == "step.start") {
      EXPECT_LE(++running[d], 1) << d << " at " << e["time"];
    }
    if (e["kind"] == "step.complete" || e["kind"] == "step.fail") --running[d];
  }
  EXPECT_EQ(events.back()["kind"], "state");
  const json sum = json::parse(cellvisor::test::read_file(summary));
  EXPECT_EQ(sum["state"], "Complete");
  EXPECT_EQ(sum["workpieces_done"], 3);
  EXPECT_GT(sum["makespan_s"].get<double>(), 3 * 80.0);  // milling alone is ~80 s a workpiece
}

// A soak run: 1,000 workpieces in virtual time, Robot B's milling and the stage's moves failing
// at random (seeded), every failure routed by its code back into the net to be done again (a
// recovery sub-net of one retry transition each), and Robot B also raising device faults
// (following_error, seeded) that are routed into robotB.fault: the step it ran fails by the same
// code into its retry, and a recovery sub-net resets the robot (the supervisor's reset_fault) and
// re-homes it, from idle or with a roughed part in it, and resets it again if it faults right
// after a reset. The cell's stated invariants (the stage zone, which also holds Robot B homing
// over a part, and the stage still while worked) are watched after every firing. The cell never
// holds, and every workpiece goes through every step of its path exactly once to the end.
TEST(Cellvisord, ASoakOfAThousandWorkpiecesWithRoutedFailuresNeverBreaksAnInvariant) {
  const std::string log = scratch("soak.jsonl"), summary = scratch("soak.json");
  std::remove(log.c_str());
  const std::string reset = R"("do": {"device": "robotB", "instruction": "reset_fault"})";
  const std::string sets =
      " --set '/devices/robotB/seed=11' --set '/devices/stage/seed=12'"
      " --set '/devices/robotB/instructions/mill/failure_rate=0.05'"
      " --set '/devices/robotB/instructions/mill/fault_rate=0.03'"
      " --set '/devices/robotB/instructions/mill/fault_code=\"following_error\"'"
      " --set '/devices/robotB/instructions/home={\"duration_s\": 4}'"
      " --set '/devices/robotB/on_fault={\"following_error\": {\"robotB.fault\": 1}}'"
      " --set '/devices/stage/instructions/move/failure_rate=0.03'"
      " --set '/net/places/B.retry={\"kind\": \"workpiece\"}'"
      " --set '/net/places/S.retry_B={\"kind\": \"workpiece\"}'"
      " --set '/net/places/S.retry_A={\"kind\": \"workpiece\"}'"
      " --set '/net/places/robotB.fault={}' --set '/net/places/robotB.rehome={}'"
      " --set '/net/places/robotB.rehome_busy={\"kind\": \"workpiece\"}'"
      " --set '/zones/stage/places/3=\"robotB.rehome_busy\"'"
      " --set '/net/transitions/B_mill/on_failure={\"simulated_failure\": {\"B.retry\": 1}, "
      "\"following_error\": {\"B.retry\": 1}}'"
      " --set '/net/transitions/B_finish/on_failure={\"simulated_failure\": {\"robotB.roughed\": "
      "1}, \"following_error\": {\"robotB.roughed\": 1}}'"
      " --set '/net/transitions/B_again={\"in\": {\"B.retry\": 1}, \"out\": {\"stage.raw_B\": 1, "
      "\"robotB.idle\": 1}}'"
      " --set '/net/transitions/B_reset={\"in\": {\"robotB.fault\": 1, \"robotB.idle\": 1}, "
      "\"out\": {\"robotB.rehome\": 1}, " +
      reset +
      "}'"
      " --set '/net/transitions/B_reset_again={\"in\": {\"robotB.fault\": 1, \"robotB.rehome\": "
      "1}, \"out\": {\"robotB.rehome\": 1}, " +
      reset +
      "}'"
      " --set '/net/transitions/B_home={\"in\": {\"robotB.rehome\": 1}, \"out\": {\"robotB.idle\": "
      "1}, \"do\": {\"device\": \"robotB\", \"instruction\": \"home\"}}'"
      " --set '/net/transitions/B_reset_busy={\"in\": {\"robotB.fault\": 1, \"robotB.roughed\": "
      "1}, \"out\": {\"robotB.rehome_busy\": 1}, " +
      reset +
      "}'"
      " --set '/net/transitions/B_reset_busy_again={\"in\": {\"robotB.fault\": 1, "
      "\"robotB.rehome_busy\": 1}, \"out\": {\"robotB.rehome_busy\": 1}, " +
      reset +
      "}'"
      " --set '/net/transitions/B_home_busy={\"in\": {\"robotB.rehome_busy\": 1}, \"out\": "
      "{\"robotB.roughed\": 1}, \"do\": {\"device\": \"robotB\", \"instruction\": \"home\"}}'"
      " --set '/net/transitions/S_to_B/on_failure={\"simulated_failure\": {\"S.retry_B\": 1, "
      "\"stage.idle\": 1}}'"
      " --set '/net/transitions/S_again_B={\"in\": {\"S.retry_B\": 1}, \"out\": "
      "{\"stage.loaded_A\": 1}}'"
      " --set '/net/transitions/S_to_A/on_failure={\"simulated_failure\": {\"S.retry_A\": 1, "
      "\"stage.idle\": 1}}'"
      " --set '/net/transitions/S_again_A={\"in\": {\"S.retry_A\": 1}, \"out\": "
      "{\"stage.milled_B\": 1}}'";
  // The recovery sub-net is sound with the rest of the net (a small batch: the state space of
  // 1,000 is beyond the analysis).
  auto check =
      run(kDaemon + " --check " + kCell + " --param workpieces=3" + sets, scratch("soak_check"));
  ASSERT_EQ(check.exit_code, 0) << check.err;
  EXPECT_NE(check.out.find("Deadlock-free: holds"), std::string::npos) << check.out;
  EXPECT_NE(
      check.out.find("B_reset_busy, B_home_busy, B_finish (fault of robotB: following_error)"),
      std::string::npos)
      << check.out;

  auto r = run(kDaemon + " " + kCell + " --virtual-time --autostart --exit-when-complete --param workpieces=1000" +
                   sets + " --event-log " + log + " --summary-json " + summary,
               scratch("soak"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json sum = json::parse(cellvisor::test::read_file(summary));
  EXPECT_EQ(sum["state"], "Complete");
  EXPECT_EQ(sum["workpieces_done"], 1000);

  const auto events = cellvisor::test::read_json_lines(log);
  std::map<std::pair<int, std::string>, int> completed;
  std::map<std::string, int> failed, by_fault, recoveries;
  int faults = 0;
  for (const auto& e : events) {
    ASSERT_NE(e["kind"], "property.violated") << e.dump();
    if (e["kind"] == "state") {
      ASSERT_NE(e["state"], "Held") << e.dump();
    }
    if (e["kind"] == "step.complete" && e.contains("workpiece"))
      ++completed[{e["workpiece"].get<int>(), e["transition"].get<std::string>()}];
    if (e["kind"] == "step.complete") {
      const std::string t = e["transition"];
      if (t.rfind("B_reset", 0) == 0 || t.rfind("B_home", 0) == 0) ++recoveries[t];
    }
    if (e["kind"] == "step.fail") {
      EXPECT_EQ(e["routed"], "fail") << e.dump();
      const std::string code = e["error"]["code"];
      EXPECT_EQ(e["route"], code) << e.dump();
      (code == "following_error" ? by_fault : failed)[e["transition"].get<std::string>()]++;
    }
    if (e["kind"] == "device.fault") {
      ++faults;
      EXPECT_EQ(e["device"], "robotB") << e.dump();
      EXPECT_EQ(e["routed"], "following_error") << e.dump();
      EXPECT_EQ(e["tokens"], json({{"robotB.fault", 1}})) << e.dump();
    }
  }
  // Failures happened on each routed step, in about the proportions asked for.
  for (const char* t : {"B_mill", "B_finish", "S_to_B", "S_to_A"}) EXPECT_GT(failed[t], 5) << t;
  // Device faults during both of Robot B's steps, each recovered once: reset, then home.
  EXPECT_GT(by_fault["B_mill"], 5);
  EXPECT_GT(by_fault["B_finish"], 5);
  EXPECT_EQ(faults, by_fault["B_mill"] + by_fault["B_finish"]);
  EXPECT_EQ(recoveries["B_reset"] + recoveries["B_reset_busy"], faults);
  EXPECT_EQ(recoveries["B_home"], recoveries["B_reset"]);
  EXPECT_EQ(recoveries["B_home_busy"], recoveries["B_reset_busy"]);
  std::cout << "failures routed: B_mill " << failed["B_mill"] << ", B_finish " << failed["B_finish"]
            << ", S_to_B " << failed["S_to_B"] << ", S_to_A " << failed["S_to_A"]
            << "; device faults routed: " << faults << " (during B_mill " << by_fault["B_mill"]
            << ", B_finish " << by_fault["B_finish"] << ")\n";
  for (int wp = 1; wp <= 1000; ++wp)
    for (const char* t : {"A_pick_raw", "A_place_stage", "S_to_B", "B_mill", "B_finish", "S_to_A",
                          "A_pick_done", "A_place_fixture"})
      ASSERT_EQ((completed[{wp, t}]), 1) << "workpiece " << wp << " " << t;
}

TEST(Cellvisord, AnInjectedFailureEndsHeldNamingTheStep) {
  auto r = run(kDaemon + " " + kCell + " --virtual-time --autostart --exit-when-complete --progress" +
                   " --set '/devices/robotB/instructions/mill/fail_on=[2]'",
               scratch("fail"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("cell ended Held: step B_finish on robotB failed: simulated_failure"), std::string::npos) << r.err;
  EXPECT_NE(r.out.find("FAILED"), std::string::npos);
}

TEST(Cellvisord, ProgressShowsStepsAndASummary) {
  auto r = run(kDaemon + " " + kCell + " --virtual-time --autostart --exit-when-complete --progress --log-level warn",
               scratch("progress"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("start    A_pick_raw        robotA.pick         workpiece 1"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("workpieces done     4"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("utilisation"), std::string::npos);
  EXPECT_NE(r.out.find("robotB"), std::string::npos);
}

TEST(Cellvisord, CheckValidatesAndExits) {
  auto ok = run(kDaemon + " --check " + kCell, scratch("check"));
  EXPECT_EQ(ok.exit_code, 0) << ok.err;
  EXPECT_NE(ok.out.find("cell \"light-machining\" is valid"), std::string::npos) << ok.out;

  auto bad = run(kDaemon + " --check " + kCell + " --set '/net/transitions/A_pick_raw/do/device=\"robotC\"'" +
                     " --set '/net/transitions/S_to_B/do/instruction=\"teleport\"'",
                 scratch("check_bad"));
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("/net/transitions/A_pick_raw/do/device: no device \"robotC\""), std::string::npos) << bad.err;
}

TEST(Cellvisord, ReportsEveryBindingErrorAtOnce) {
  auto bad = run(kDaemon + " --check " + kCell + " --set '/net/transitions/S_to_B/do/instruction=\"teleport\"'" +
                     " --set '/net/transitions/B_mill/do/args={\"program\": 7}'",
                 scratch("bindings"));
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("/net/transitions/S_to_B/do/instruction: device \"stage\" (sim_device) has no instruction \"teleport\""),
            std::string::npos)
      << bad.err;
  EXPECT_NE(bad.err.find("/net/transitions/B_mill/do/args/program"), std::string::npos) << bad.err;
  EXPECT_NE(bad.err.find("2 errors"), std::string::npos) << bad.err;
}

TEST(Cellvisord, RefusesUsageErrorsAndMissingFiles) {
  auto missing = run(kDaemon + " /no/such/cell.json", scratch("missing"));
  EXPECT_EQ(missing.exit_code, 2);
  EXPECT_NE(missing.err.find("/no/such/cell.json: /: cannot read the cell file"), std::string::npos) << missing.err;
  auto usage = run(kDaemon + " " + kCell + " --param workpieces=many", scratch("usage"));
  EXPECT_EQ(usage.exit_code, 64);
  auto version = run(kDaemon + " --version", scratch("version"));
  EXPECT_EQ(version.exit_code, 0);
  EXPECT_NE(version.out.find("cellvisord "), std::string::npos);
}

TEST(Cellvisord, SigtermStopsARunningCellCleanly) {
  // Real time, so the run is still going when the signal arrives.
  const std::string log = scratch("sigterm.jsonl");
  std::remove(log.c_str());
  // The signal goes once the cell is executing (its handler is in place by then), however
  // long the start takes on a busy machine; a daemon that never gets there is killed after 60 s.
  auto r = run("sh -c '" + kDaemon + " " + kCell + " --autostart --event-log " + log +
                   " & pid=$!; i=0; until grep -q Execute " + log +
                   " 2>/dev/null || [ $i -ge 1200 ]; do sleep 0.05; i=$((i+1)); done; sleep 0.3; "
                   "kill -TERM $pid; wait $pid'",
               scratch("sigterm"));
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("signal 15: stopping"), std::string::npos) << r.err;
  const auto events = cellvisor::test::read_json_lines(log);
  ASSERT_FALSE(events.empty());
  // The running step was cancelled and the devices deactivated before the exit.
  bool cancelled = false, deactivated = false;
  for (const auto& e : events) {
    if (e["kind"] == "step.fail" && e["error"]["code"] == "cancelled") cancelled = true;
    if (e["kind"] == "device.state" && e["state"] == "inactive") deactivated = true;
  }
  EXPECT_TRUE(cancelled);
  EXPECT_TRUE(deactivated);
  EXPECT_EQ(events.back()["state"], "Stopped");
}

TEST(Cellvisord, RefusesToRunAnUnsoundCellUnlessAllowed) {
  const std::string broken = " --param workpieces=3"
                             " --set '/net/transitions/A_pick_raw/in={\"fixture.raw\":1,\"fixture.ready\":1,\"robotA.idle\":1}'"
                             " --set '/net/transitions/A_place_stage/in={\"robotA.holding\":1,\"stage.free_A\":1}'";
  auto check = run(kDaemon + " --check --json " + kCell + broken, scratch("unsound_check"));
  EXPECT_EQ(check.exit_code, 2);
  const json report = json::parse(check.out);
  EXPECT_FALSE(report["sound"].get<bool>());
  EXPECT_FALSE(report["analysis"].empty());

  auto refused = run(kDaemon + " " + kCell + broken + " --virtual-time --autostart --exit-when-complete", scratch("unsound"));
  EXPECT_EQ(refused.exit_code, 2);
  EXPECT_NE(refused.err.find("the net can deadlock"), std::string::npos) << refused.err;
  EXPECT_NE(refused.err.find("A_pick_raw A_place_stage S_to_B B_mill"), std::string::npos) << refused.err;

  // Allowed, it runs into the deadlock the analysis predicted and ends Held.
  auto allowed = run(kDaemon + " " + kCell + broken + " --allow-unsound --virtual-time --autostart --exit-when-complete",
                     scratch("unsound_allowed"));
  EXPECT_EQ(allowed.exit_code, 1);
  EXPECT_NE(allowed.err.find("deadlock"), std::string::npos) << allowed.err;
}

// Device events are inputs the supervisor does not control: --check says the cell depends on
// them, the event place grows without bound when they are buffered, and a run allowed anyway
// holds as soon as nothing is left that could send the missing event.
TEST(Cellvisord, ACellThatDependsOnDeviceEventsIsNotCalledSound) {
  const std::string cell = std::string(CELLVISOR_SOURCE_DIR) + "/tests/server/app/event_cell.json";
  auto check = run(kDaemon + " --check " + cell, scratch("events_check"));
  EXPECT_EQ(check.exit_code, 2) << check.out << check.err;
  EXPECT_NE(check.out.find("NOT SOUND"), std::string::npos) << check.out;
  EXPECT_NE(check.out.find("the net can wait for device events that may never come"),
            std::string::npos)
      << check.out;
  EXPECT_NE(check.out.find("\"see\" waits for event \"part_seen\" of device \"eye\""),
            std::string::npos)
      << check.out;
  EXPECT_NE(
      check.out.find("place events.eye.part_seen keeps event \"part_seen\" of device \"eye\""),
      std::string::npos)
      << check.out;
  EXPECT_NE(check.out.find("events.eye.part_seen: unbounded [uncontrolled input]"),
            std::string::npos)
      << check.out;

  // Dropped, the events bound nothing, but the cell still waits for them.
  auto drop = run(
      kDaemon + " --check --json " + cell + " --set '/events={\"eye\": {\"part_seen\": \"drop\"}}'",
      scratch("events_drop"));
  EXPECT_EQ(drop.exit_code, 2) << drop.err;
  const json report = json::parse(drop.out);
  EXPECT_FALSE(report["sound"].get<bool>());
  EXPECT_EQ(report["analysis"]["properties"]["bounded"]["verdict"], "holds") << drop.out;
  EXPECT_EQ(report["analysis"]["properties"]["waits_for_inputs"]["verdict"], "violated")
      << drop.out;

  auto allowed =
      run(kDaemon + " " + cell + " --allow-unsound --virtual-time --autostart --exit-when-complete",
          scratch("events_run"));
  EXPECT_EQ(allowed.exit_code, 1) << allowed.err;
  EXPECT_NE(allowed.err.find("nothing can happen any more"), std::string::npos) << allowed.err;
  EXPECT_NE(allowed.err.find("waiting (1)"), std::string::npos) << allowed.err;
}

TEST(Cellvisord, ChecksABarePnmlNet) {
  const std::string pnml = ::testing::TempDir() + "/cellvisord_cell.pnml";
  auto exported = run(kDaemon + " " + kCell + " --export-pnml " + pnml, scratch("export"));
  ASSERT_EQ(exported.exit_code, 0) << exported.err;
  auto r = run(kDaemon + " --check --json " + pnml, scratch("pnml"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json report = json::parse(r.out);
  EXPECT_GT(report.dump().size(), 100u);
  EXPECT_NE(r.out.find("deadlock"), std::string::npos);
}

// The cell's stated properties (the stage zone and two more) are proved by --check; a zone that
// the net can break makes the cell unsound, with the steps that break it, and refuses to run.
TEST(Cellvisord, ChecksTheStatedPropertiesAndRefusesACellThatBreaksOne) {
  auto ok = run(kDaemon + " --check " + kCell, scratch("properties_check"));
  EXPECT_EQ(ok.exit_code, 0) << ok.out << ok.err;
  EXPECT_NE(ok.out.find("Property zone stage [AG (robotA.holding + robotA.returning + "
                        "robotB.roughed <= 1)]: holds"),
            std::string::npos)
      << ok.out;
  EXPECT_NE(ok.out.find("Property batch_can_finish"), std::string::npos) << ok.out;
  EXPECT_NE(ok.out.find("Property stage_still_while_worked"), std::string::npos) << ok.out;

  // Robot A idle while Robot B mills is normal: as a zone it is broken at once.
  const std::string broken = " --set '/zones/stage/places=[\"robotA.idle\",\"robotB.roughed\"]'";
  auto bad = run(kDaemon + " --check " + kCell + broken, scratch("properties_bad"));
  EXPECT_EQ(bad.exit_code, 2) << bad.out << bad.err;
  EXPECT_NE(bad.out.find("NOT SOUND: property \"zone stage\" is violated"), std::string::npos)
      << bad.out;
  EXPECT_NE(bad.out.find("(shortest firing sequence: A_pick_raw A_place_stage S_to_B B_mill)"),
            std::string::npos)
      << bad.out;
  auto refused =
      run(kDaemon + " " + kCell + broken + " --virtual-time --autostart --exit-when-complete",
          scratch("properties_refused"));
  EXPECT_EQ(refused.exit_code, 2);
  EXPECT_NE(refused.err.find("property \"zone stage\" is violated"), std::string::npos)
      << refused.err;
}

TEST(Cellvisord, AnswersAContestPropertyFileInTheContestsFormat) {
  const std::string dir =
      std::string(CELLVISOR_SOURCE_DIR) + "/tests/server/petri/mcc/FMS-PT-00002/";
  auto r =
      run(kDaemon + " --check " + dir + "model.pnml --properties " + dir + "CTLFireability.xml",
          scratch("mcc"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::ifstream expected_file(dir + "FMS-PT-00002-CTLF.out");
  std::map<std::string, std::string> expected, got;
  auto read = [](std::istream& in, std::map<std::string, std::string>& out) {
    for (std::string line; std::getline(in, line);) {
      std::istringstream words(line);
      std::string formula, id, value;
      if (words >> formula >> id >> value && formula == "FORMULA") out[id] = value;
    }
  };
  read(expected_file, expected);
  std::istringstream out(r.out);
  read(out, got);
  EXPECT_EQ(got.size(), 16u) << r.out;
  EXPECT_EQ(got, expected);

  auto missing = run(kDaemon + " --check " + dir + "model.pnml --properties " + dir + "nothing.xml",
                     scratch("mcc_missing"));
  EXPECT_EQ(missing.exit_code, 2);
  EXPECT_NE(missing.err.find("nothing.xml: cannot open the file"), std::string::npos)
      << missing.err;
}
