// cell.reload against the real cellvisord: the cell file it was started with is edited on disk
// and reloaded without a restart; broken edits are refused with located diagnostics while the
// old cell keeps running; subscribers see one gap-free event sequence across reloads.
#include <gtest/gtest.h>

#include <cellvisor/server/api/errors.hpp>
#include <map>

#include "api_harness.hpp"
#include "support/run.hpp"

using namespace apitest;
namespace code = cellvisor::server::api::code;
using cellvisor::server::api::ApiClient;
using ojson = nlohmann::ordered_json;

namespace {

int error_code(const json& reply) {
  return reply.at("error").at("code").get<int>();
}

// A folder of its own holding an editable copy of the API test cell.
class CellCopy {
 public:
  CellCopy() {
    static int counter = 0;
    dir_ = fs::temp_directory_path() /
           ("cellvisor-reload-" + std::to_string(::getpid()) + "-" + std::to_string(++counter));
    fs::create_directories(dir_ / "plugins");
    fs::copy_file(test_cell(), file());
  }
  ~CellCopy() {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  fs::path file() const { return dir_ / "cell.json"; }
  const fs::path& dir() const { return dir_; }
  ojson read() const { return ojson::parse(slurp(file())); }
  void write(const ojson& j) const { std::ofstream(file()) << j.dump(2) << "\n"; }
  void write_text(const std::string& text) const { std::ofstream(file()) << text; }

 private:
  fs::path dir_;
};

// The API test cell with an oven baking every formed part: a third device and a fourth step.
ojson with_oven(ojson cell) {
  cell["devices"]["oven"] = {{"type", "sim_device"},
                             {"instructions", {{"bake", {{"duration_s", 0.1}}}}}};
  cell["net"]["places"]["baked"] = {{"kind", "workpiece"}};
  cell["net"]["places"]["oven.idle"] = {{"tokens", 1}, {"kind", "resource"}};
  cell["net"]["transitions"]["form"]["out"] = {{"baked", 1}};
  cell["net"]["transitions"]["bake"] = {{"in", {{"baked", 1}, {"oven.idle", 1}}},
                                        {"out", {{"formed", 1}, {"oven.idle", 1}}},
                                        {"do", {{"device", "oven"}, {"instruction", "bake"}}}};
  cell["parameters"]["workpieces"]["default"] = 4;
  return cell;
}

// Every event notification until the cell reports `state` (that one included).
std::vector<json> events_until(ApiClient& c, const std::string& state) {
  std::vector<json> out;
  for (;;) {
    auto n = c.next_notification(std::chrono::milliseconds(20000));
    if (!n) throw std::runtime_error("no event before state " + state);
    if ((*n)["method"] != "event") continue;
    out.push_back((*n)["params"]);
    if (out.back()["kind"] == "state" && out.back()["state"] == state) return out;
  }
}

int count(const std::vector<json>& events, const std::string& kind, const std::string& transition) {
  int n = 0;
  for (const auto& e : events) n += e["kind"] == kind && e.value("transition", "") == transition;
  return n;
}

std::vector<std::string> names(const json& list) {
  std::vector<std::string> out;
  for (const auto& x : list) out.push_back(x["name"]);
  return out;
}

// Starts the cell and waits for Complete on `watch`, which is subscribed to state events at least.
std::vector<json> run_to_complete(ApiClient& op, ApiClient& watch) {
  op.call("cell.command", {{"command", "start"}});
  return events_until(watch, "Complete");
}

}  // namespace

TEST(ApiReload, AnEditedCellReplacesTheRunningOneAndRunsToComplete) {
  CellCopy copy;
  Daemon d({"--virtual-time"}, true, true, copy.file());
  auto admin = d.client(kAdminToken);
  auto op = d.client(kOperatorToken);
  auto sub = d.client(kObserverToken);
  const std::uint64_t first = sub.call("events.subscribe")["seq"].get<std::uint64_t>() + 1;

  std::vector<json> seen = run_to_complete(op, sub);
  EXPECT_EQ(count(seen, "step.complete", "unload"), 3);
  const json old_desc = admin.call("cell.describe");
  EXPECT_EQ(old_desc["generation"], 1);

  copy.write(with_oven(copy.read()));
  json r = admin.call("cell.reload");
  EXPECT_EQ(r["cell"], "api-test");
  EXPECT_EQ(r["generation"], 2);
  EXPECT_EQ(r["file"], copy.file().string());
  EXPECT_EQ(r["parameters"]["workpieces"], 4);
  EXPECT_EQ(r["state"], "Idle");
  EXPECT_EQ(r["warnings"], json::array());

  json desc = admin.call("cell.describe");
  EXPECT_EQ(desc["generation"], 2);
  EXPECT_EQ(names(desc["devices"]), (std::vector<std::string>{"robot", "press", "oven"}));
  EXPECT_EQ(names(desc["net"]["transitions"]),
            (std::vector<std::string>{"load", "form", "unload", "bake"}));
  EXPECT_EQ(desc["parameters"]["workpieces"], 4);
  // The analysis shown is the new net's: 4 workpieces through a longer line have more states.
  ASSERT_TRUE(desc.contains("analysis"));
  EXPECT_EQ(desc["analysis"]["properties"]["deadlock_free"]["verdict"], "holds")
      << desc["analysis"].dump();
  EXPECT_GT(desc["analysis"]["state_space"]["states"].get<int>(),
            old_desc["analysis"]["state_space"]["states"].get<int>());
  EXPECT_EQ(op.call("device.status", {{"device", "oven"}})["state"], "active");
  EXPECT_EQ(op.call("net.marking")["places"]["raw"], 4);

  std::vector<json> second = run_to_complete(op, sub);
  seen.insert(seen.end(), second.begin(), second.end());
  EXPECT_EQ(count(second, "step.complete", "bake"), 4);
  EXPECT_EQ(op.call("net.marking")["places"]["done"], 4);

  // The request's params override the file's for this reload only.
  json six = admin.call("cell.reload", {{"params", {{"workpieces", 6}}}});
  EXPECT_EQ(six["generation"], 3);
  EXPECT_EQ(six["parameters"]["workpieces"], 6);
  std::vector<json> third = run_to_complete(op, sub);
  seen.insert(seen.end(), third.begin(), third.end());
  EXPECT_EQ(count(third, "step.complete", "bake"), 6);

  // One subscription saw everything, numbered without a gap, the reloads included.
  ASSERT_FALSE(seen.empty());
  EXPECT_EQ(seen.front()["seq"], first);
  std::vector<int> generations;
  for (std::size_t i = 0; i < seen.size(); ++i) {
    ASSERT_EQ(seen[i]["seq"].get<std::uint64_t>(), first + i) << seen[i].dump();
    if (seen[i]["kind"] == "cell.reloaded") {
      generations.push_back(seen[i]["generation"]);
      EXPECT_EQ(seen[i]["cell"], "api-test");
    }
  }
  EXPECT_EQ(generations, (std::vector<int>{2, 3}));
  EXPECT_NE(d.stderr_text().find("reloaded from " + copy.file().string() + " (generation 2)"),
            std::string::npos);
}

TEST(ApiReload, BrokenEditsAreRefusedWithLocatedDiagnosticsAndTheOldCellStillRuns) {
  CellCopy copy;
  Daemon d({"--virtual-time"}, true, true, copy.file());
  auto admin = d.client(kAdminToken);
  auto op = d.client(kOperatorToken);
  auto sub = d.client(kObserverToken);
  sub.call("events.subscribe", {{"kinds", {"state", "cell"}}});
  const ojson good = copy.read();
  const std::string file = copy.file().string();

  auto refused = [&](const json& params = json::object()) {
    json reply = admin.request("cell.reload", params);
    EXPECT_EQ(error_code(reply), code::kInvalidCell) << reply.dump();
    EXPECT_NE(reply["error"]["message"].get<std::string>().find("the cell in use is unchanged"),
              std::string::npos);
    json diags = reply["error"]["data"]["diagnostics"];
    for (const auto& x : diags) EXPECT_EQ(x["file"], file) << x.dump();
    EXPECT_EQ(reply["error"]["data"]["generation"], 1);
    return diags;
  };

  // Not JSON at all.
  copy.write_text(slurp(copy.file()).substr(0, 200));
  json diags = refused();
  ASSERT_EQ(diags.size(), 1u);

  // Two mistakes of meaning, both reported: an arc to a place that does not exist and an
  // instruction the robot does not declare.
  ojson bad = good;
  bad["net"]["transitions"]["form"]["out"] = {{"formd", 1}};
  bad["net"]["transitions"]["unload"]["do"]["instruction"] = "polish";
  copy.write(bad);
  diags = refused();
  std::vector<std::string> pointers;
  for (const auto& x : diags) pointers.push_back(x["pointer"]);
  EXPECT_NE(std::find(pointers.begin(), pointers.end(), "/net/transitions/form/out/formd"),
            pointers.end())
      << diags.dump();

  // The instruction alone: found once the devices are configured.
  bad = good;
  bad["net"]["transitions"]["unload"]["do"]["instruction"] = "polish";
  copy.write(bad);
  diags = refused();
  ASSERT_EQ(diags.size(), 1u) << diags.dump();
  EXPECT_EQ(diags[0]["pointer"], "/net/transitions/unload/do/instruction");
  EXPECT_NE(diags[0]["message"].get<std::string>().find("polish"), std::string::npos);

  // A net that can deadlock: unload keeps the robot.
  bad = good;
  bad["net"]["transitions"]["unload"]["out"] = {{"done", 1}};
  copy.write(bad);
  diags = refused();
  ASSERT_EQ(diags.size(), 1u) << diags.dump();
  EXPECT_EQ(diags[0]["pointer"], "/net");
  EXPECT_NE(diags[0]["message"].get<std::string>().find("the net can deadlock"), std::string::npos)
      << diags.dump();

  // A parameter the cell does not have, and one out of its range.
  copy.write(good);
  diags = refused({{"params", {{"workpiecez", 2}}}});
  ASSERT_EQ(diags.size(), 1u);
  EXPECT_EQ(diags[0]["pointer"], "/parameters");
  refused({{"params", {{"workpieces", 0}}}});
  // Params are integers, and a path to another file cannot be given.
  EXPECT_EQ(error_code(admin.request("cell.reload", {{"params", {{"workpieces", "6"}}}})),
            code::kInvalidParams);
  EXPECT_EQ(error_code(admin.request("cell.reload", {{"file", "/etc/passwd"}})),
            code::kInvalidParams);
  for (const char* number : {"6.5", "1e300", "18446744073709551615"}) {
    RawConnection raw(d.port());
    raw.send(rpc(1, "session.login", {{"token", kAdminToken}}).dump() + "\n");
    raw.message();
    raw.send(std::string(R"({"jsonrpc":"2.0","id":2,"method":"cell.reload","params":{"params":{"workpieces":)") +
             number + "}}}\n");
    json reply = raw.message();
    EXPECT_EQ(error_code(reply), code::kInvalidParams) << number << ": " << reply.dump();
    EXPECT_EQ(reply["error"]["data"]["pointer"], "/params/params/workpieces") << number << ": " << reply.dump();
  }

  // The old cell, untouched, still runs to Complete; no reload was announced.
  EXPECT_EQ(admin.call("cell.describe")["generation"], 1);
  std::vector<json> events = run_to_complete(op, sub);
  for (const auto& e : events) EXPECT_NE(e["kind"], "cell.reloaded");
  EXPECT_EQ(op.call("net.marking")["places"]["done"], 3);
}

TEST(ApiReload, OnlyAdminsReloadAndOnlyWhileTheCellIsNotRunning) {
  CellCopy copy;
  Daemon d({"--virtual-time"}, true, true, copy.file());
  auto op = d.client(kOperatorToken);
  json denied = op.request("cell.reload");
  EXPECT_EQ(error_code(denied), code::kForbidden);
  EXPECT_EQ(denied["error"]["data"]["required"], "admin");
  auto observer = d.client(kObserverToken);
  EXPECT_EQ(error_code(observer.request("cell.reload")), code::kForbidden);
  auto anonymous = d.client();
  EXPECT_EQ(error_code(anonymous.request("cell.reload")), code::kNotAuthenticated);
  json methods = anonymous.call("server.info")["methods"];
  EXPECT_NE(std::find(methods.begin(), methods.end(), "cell.reload"), methods.end());

  // In Manual mode nothing is dispatched, so the cell stays in Execute for as long as needed.
  auto admin = d.client(kAdminToken);
  admin.call("events.subscribe", {{"kinds", {"state"}}});
  op.call("cell.command", {{"mode", "manual"}});
  op.call("cell.command", {{"command", "start"}});
  events_until(admin, "Execute");
  json refused = admin.request("cell.reload");
  EXPECT_EQ(error_code(refused), code::kInvalidState) << refused.dump();
  EXPECT_EQ(refused["error"]["data"]["state"], "Execute");
  EXPECT_EQ(refused["error"]["message"],
            "cell.reload: the cell cannot be reloaded in state Execute (only in Idle, Stopped, "
            "Complete or Aborted)");

  // Held is not a rest either. The mode changes there; then the same cell runs to Complete.
  op.call("cell.command", {{"command", "hold"}});
  events_until(admin, "Held");
  EXPECT_EQ(admin.request("cell.reload")["error"]["data"]["state"], "Held");
  op.call("cell.command", {{"mode", "production"}});
  op.call("cell.command", {{"command", "unhold"}});
  events_until(admin, "Complete");
  EXPECT_EQ(op.call("net.marking")["places"]["done"], 3);
  EXPECT_EQ(admin.call("cell.describe")["generation"], 1);
}

TEST(ApiReload, ASecondReloadWhileTheFirstIsCheckedIsBusy) {
  CellCopy copy;
  Daemon d({"--virtual-time"}, true, true, copy.file());
  RawConnection c(d.port());
  c.send(rpc(1, "session.login", {{"token", kAdminToken}}).dump() + "\n");
  ASSERT_TRUE(c.message().contains("result"));
  // One batch: the second request is handled while the first one's analysis runs.
  c.send(json::array({rpc(2, "cell.reload"), rpc(3, "cell.reload")}).dump() + "\n");
  json replies = c.message();
  ASSERT_TRUE(replies.is_array()) << replies.dump();
  ASSERT_EQ(replies.size(), 2u);
  std::map<int, json> by_id;
  for (const auto& r : replies) by_id[r["id"].get<int>()] = r;
  EXPECT_EQ(by_id[2]["result"]["generation"], 2) << replies.dump();
  EXPECT_EQ(by_id[3]["error"]["code"], code::kReloadInProgress) << replies.dump();
}

TEST(ApiReload, APluginInstalledAfterStartIsFoundByTheReload) {
  CellCopy copy;
  Daemon d({"--virtual-time", "--plugin-path", (copy.dir() / "plugins").string()}, true, true,
           copy.file());
  auto admin = d.client(kAdminToken);
  ojson cell = copy.read();
  cell["devices"]["marker"] = {{"type", "echo"}};
  cell["net"]["places"]["marked"] = {{"kind", "workpiece"}};
  cell["net"]["transitions"]["unload"]["out"] = {{"marked", 1}, {"robot.idle", 1}};
  cell["net"]["transitions"]["mark"] = {
      {"in", {{"marked", 1}}},
      {"out", {{"done", 1}}},
      {"do", {{"device", "marker"}, {"instruction", "echo"}, {"args", {{"n", 1}}}}}};
  copy.write(cell);

  json missing = admin.request("cell.reload");
  ASSERT_EQ(error_code(missing), code::kInvalidCell) << missing.dump();
  EXPECT_EQ(missing["error"]["data"]["diagnostics"][0]["pointer"], "/devices/marker/type");

  fs::copy_file(TEST_PLUGIN_DIR "/cellvisor_test_good.so",
                copy.dir() / "plugins" / "cellvisor_test_good.so");
  json r = admin.call("cell.reload");
  EXPECT_EQ(r["generation"], 2);
  json plugins = admin.call("plugins.list");
  bool found = false;
  for (const auto& p : plugins) found |= p["name"] == "test_good";
  EXPECT_TRUE(found) << plugins.dump();

  admin.call("events.subscribe", {{"kinds", {"state", "step.complete"}}, {"devices", {"marker"}}});
  auto op = d.client(kOperatorToken);
  op.call("cell.command", {{"command", "start"}});
  int marked = 0;
  for (;;) {
    auto n = admin.next_notification(std::chrono::milliseconds(20000));
    ASSERT_TRUE(n) << "no step of the new device";
    if ((*n)["params"]["kind"] == "step.complete" && ++marked == 3) break;
  }
  EXPECT_EQ(op.call("net.marking")["places"]["done"], 3);
}

TEST(ApiReload, CellctlReloadPrintsTheNewGenerationOrEveryDiagnostic) {
  CellCopy copy;
  Daemon d({"--virtual-time"}, true, true, copy.file());
  const std::string ctl = "CELLVISOR_TOKEN=" + kAdminToken + " " + bin("cellctl").string() + " --host 127.0.0.1:" +
                          std::to_string(d.port()) + " reload";
  const std::string scratch = (copy.dir() / "cellctl").string();

  auto r = cellvisor::test::run(ctl + " --param workpieces=2", scratch);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.out, "reloaded cell api-test (generation 2), now Idle\n");

  ojson bad = copy.read();
  bad["net"]["transitions"]["form"]["do"]["device"] = "presss";
  bad["net"]["transitions"]["unload"]["out"] = {{"dnoe", 1}, {"robot.idle", 1}};
  copy.write(bad);
  r = cellvisor::test::run(ctl, scratch);
  EXPECT_EQ(r.exit_code, 1) << r.err;  // refused by the server
  const std::string file = copy.file().string();
  EXPECT_NE(r.err.find("error: " + file + ": /net/transitions/form/do/device: "), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("error: " + file + ": /net/transitions/unload/out/dnoe: "), std::string::npos) << r.err;

  r = cellvisor::test::run(ctl + " --param workpieces", scratch);
  EXPECT_EQ(r.exit_code, 64) << r.err;
  EXPECT_NE(r.err.find("expected NAME=INTEGER: workpieces"), std::string::npos) << r.err;
  r = cellvisor::test::run("CELLVISOR_TOKEN=" + kOperatorToken + " " + bin("cellctl").string() + " --host 127.0.0.1:" +
                               std::to_string(d.port()) + " reload",
                           scratch);
  EXPECT_EQ(r.exit_code, 2) << r.err;  // not authorised
  EXPECT_EQ(d.client(kObserverToken).call("cell.describe")["parameters"]["workpieces"], 2);
}
