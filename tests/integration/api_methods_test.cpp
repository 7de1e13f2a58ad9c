// Every method and error code of the control API, against the real cellvisord process.
#include <gtest/gtest.h>

#include <cellvisor/server/api/errors.hpp>

#include "api_harness.hpp"

using namespace apitest;
namespace code = cellvisor::server::api::code;
using cellvisor::server::api::ApiClient;

namespace {

int error_code(const json& reply) { return reply.at("error").at("code").get<int>(); }

// Waits for an event of `kind` (and state, if given) among the notifications.
json wait_event(ApiClient& c, const std::string& kind, const std::string& state = {},
               const std::string& transition = {}) {
  for (;;) {
    auto n = c.next_notification(std::chrono::milliseconds(5000));
    if (!n) throw std::runtime_error("no " + kind + " " + state + " event");
    if ((*n)["method"] != "event") continue;
    const json& e = (*n)["params"];
    if (e["kind"] == kind && (state.empty() || e.value("state", "") == state) &&
        (transition.empty() || e.value("transition", "") == transition))
      return e;
  }
}

class ApiMethods : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { daemon_ = new Daemon({"--virtual-time"}); }
  static void TearDownTestSuite() {
    delete daemon_;
    daemon_ = nullptr;
  }
  static Daemon* daemon_;
};
Daemon* ApiMethods::daemon_ = nullptr;

}  // namespace

TEST_F(ApiMethods, ServerInfoAndLoginNeedNoToken) {
  auto c = daemon_->client();
  json info = c.call("server.info");
  EXPECT_EQ(info["server"], "cellvisord");
  EXPECT_EQ(info["cell"], "api-test");
  EXPECT_EQ(info["role"], "none");
  EXPECT_EQ(info["authenticated"], false);
  EXPECT_EQ(info["limits"]["max_line_bytes"], 1 << 20);
  for (const char* m :
       {"cell.describe", "cell.state", "cell.command", "cell.estop", "net.marking", "net.fire",
        "device.list", "device.status", "device.model", "device.execute", "events.subscribe", "events.unsubscribe",
        "journal.query", "plugins.list", "plugins.describe", "session.login", "server.info"})
    EXPECT_NE(std::find(info["methods"].begin(), info["methods"].end(), m), info["methods"].end()) << m;

  json bad = c.request("session.login", {{"token", "not-a-token"}});
  EXPECT_EQ(error_code(bad), code::kLoginFailed);
  EXPECT_EQ(c.call("session.login", {{"token", kOperatorToken}})["role"], "operator");
  EXPECT_EQ(c.call("server.info")["role"], "operator");
  // The token never appears in the daemon's output.
  EXPECT_EQ(daemon_->stderr_text().find(kOperatorToken), std::string::npos);
  EXPECT_EQ(daemon_->stderr_text().find("not-a-token"), std::string::npos);
}

// What each device type accepts is public: plugins.describe answers before any login.
TEST_F(ApiMethods, PluginsDescribeNeedsNoTokenAndGivesEachTypesSettingsSchema) {
  auto c = daemon_->client();
  json all = c.call("plugins.describe");
  ASSERT_TRUE(all.is_array());
  json sim;
  for (const auto& t : all)
    if (t["type"] == "sim_device") sim = t;
  ASSERT_TRUE(sim.is_object()) << all.dump();
  EXPECT_EQ(sim["plugin"], "sim_device");
  EXPECT_EQ(sim["settings_schema"]["required"], json::array({"instructions"}));
  EXPECT_EQ(sim["settings_schema"]["properties"]["seed"]["type"], "integer");
  EXPECT_TRUE(sim["instructions"].is_null());  // a sim_device's instructions are its settings
  EXPECT_FALSE(sim.contains("file"));          // plugin files are plugins.list's, for admins
  json one = c.call("plugins.describe", {{"type", "sim_device"}});
  ASSERT_EQ(one.size(), 1u);
  EXPECT_EQ(one[0], sim);
  json bad = c.request("plugins.describe", {{"type", "sim_devise"}});
  EXPECT_EQ(error_code(bad), code::kInvalidParams);
  EXPECT_EQ(bad["error"]["message"],
            "plugins.describe: no plugin provides device type \"sim_devise\" (did you mean "
            "\"sim_device\"?)");
  EXPECT_EQ(bad["error"]["data"]["pointer"], "/params/type");
}

TEST_F(ApiMethods, EverythingElseNeedsAToken) {
  auto c = daemon_->client();
  for (const char* m : {"cell.describe", "cell.state", "net.marking", "device.list", "events.subscribe",
                        "plugins.list", "cell.estop", "cell.command"}) {
    json r = c.request(m);
    ASSERT_TRUE(r.contains("error")) << m;
    EXPECT_EQ(error_code(r), code::kNotAuthenticated) << m;
    EXPECT_EQ(r["error"]["data"]["method"], m);
  }
}

TEST_F(ApiMethods, RolesGateMethods) {
  auto obs = daemon_->client(kObserverToken);
  EXPECT_EQ(obs.call("cell.state")["state"], "Idle");
  json r = obs.request("cell.command", {{"command", "start"}});
  EXPECT_EQ(error_code(r), code::kForbidden);
  EXPECT_EQ(r["error"]["data"]["required"], "operator");
  EXPECT_EQ(error_code(obs.request("device.execute", {{"device", "robot"}, {"instruction", "wave"}})), code::kForbidden);
  EXPECT_EQ(error_code(obs.request("net.fire", {{"transition", "load"}})), code::kForbidden);
  EXPECT_EQ(error_code(obs.request("plugins.list")), code::kForbidden);
  auto op = daemon_->client(kOperatorToken);
  EXPECT_EQ(error_code(op.request("plugins.list")), code::kForbidden);
  auto admin = daemon_->client(kAdminToken);
  json plugins = admin.call("plugins.list");
  ASSERT_FALSE(plugins.empty());
  bool sim = false;
  for (const auto& p : plugins)
    for (const auto& t : p["types"]) sim |= t == "sim_device";
  EXPECT_TRUE(sim);
}

TEST_F(ApiMethods, ReadMethods) {
  auto c = daemon_->client(kObserverToken);
  json d = c.call("cell.describe");
  EXPECT_EQ(d["cell"], "api-test");
  EXPECT_EQ(d["net"]["transitions"].size(), 3u);
  EXPECT_EQ(d["devices"].size(), 2u);
  json m = c.call("net.marking");
  EXPECT_EQ(m["places"]["raw"], 3);
  EXPECT_EQ(m["places"]["robot.idle"], 1);
  EXPECT_EQ(m["enabled"], json::array({"load"}));
  json devs = c.call("device.list");
  ASSERT_EQ(devs.size(), 2u);
  EXPECT_EQ(devs[0]["name"], "robot");
  EXPECT_EQ(devs[0]["state"], "active");
  json st = c.call("device.status", {{"device", "press"}});
  EXPECT_EQ(st["name"], "press");
  json unknown = c.request("device.status", {{"device", "nosuch"}});
  EXPECT_EQ(error_code(unknown), code::kUnknownDevice);
  EXPECT_EQ(unknown["error"]["data"]["pointer"], "/params/device");
  EXPECT_EQ(error_code(c.request("journal.query", {{"since", 0}})), code::kNotAvailable);
}

TEST_F(ApiMethods, ParamsAreChecked) {
  auto c = daemon_->client(kOperatorToken);
  json r = c.request("cell.state", {{"verbose", true}});
  EXPECT_EQ(error_code(r), code::kInvalidParams);
  EXPECT_EQ(r["error"]["data"]["pointer"], "/params/verbose");
  r = c.request("device.status", {{"device", 7}});
  EXPECT_EQ(error_code(r), code::kInvalidParams);
  EXPECT_EQ(r["error"]["data"]["pointer"], "/params/device");
  r = c.request("device.status");
  EXPECT_EQ(error_code(r), code::kInvalidParams);
  r = c.request("cell.command", {{"command", "jump"}});
  EXPECT_EQ(error_code(r), code::kInvalidParams);
  EXPECT_EQ(r["error"]["data"]["pointer"], "/params/command");
  r = c.request("cell.command", {{"command", "start"}, {"mode", "manual"}});
  EXPECT_EQ(error_code(r), code::kInvalidParams);
  r = c.request("events.subscribe", {{"kinds", "state"}});
  EXPECT_EQ(error_code(r), code::kInvalidParams);
  EXPECT_EQ(r["error"]["data"]["pointer"], "/params/kinds");
  r = c.request("no.such.method");
  EXPECT_EQ(error_code(r), code::kMethodNotFound);
  r = c.request("cell.state", json::array({1, 2}));
  EXPECT_EQ(error_code(r), code::kInvalidParams);
}

// Runs last in the suite (gtest keeps declaration order): it moves the cell.
TEST_F(ApiMethods, ZCommandsManualModeAndEstop) {
  auto op = daemon_->client(kOperatorToken);
  auto watcher = daemon_->client(kObserverToken);
  json sub = watcher.call("events.subscribe", {{"kinds", {"state", "mode", "step", "estop"}}});
  EXPECT_TRUE(sub["subscribed"]);

  // A command not valid in Idle: the error lists the commands that are.
  json r = op.request("cell.command", {{"command", "unhold"}});
  EXPECT_EQ(error_code(r), code::kInvalidState);
  EXPECT_EQ(r["error"]["data"]["state"], "Idle");
  EXPECT_NE(std::find(r["error"]["data"]["commands"].begin(), r["error"]["data"]["commands"].end(), "Start"),
            r["error"]["data"]["commands"].end());

  // Manual-only methods refuse production mode.
  EXPECT_EQ(error_code(op.request("net.fire", {{"transition", "load"}})), code::kManualModeRequired);
  EXPECT_EQ(error_code(op.request("device.execute", {{"device", "robot"}, {"instruction", "wave"}})),
            code::kManualModeRequired);

  json st = op.call("cell.command", {{"mode", "manual"}});
  EXPECT_EQ(st["mode"], "Manual");
  EXPECT_EQ(wait_event(watcher, "mode")["mode"], "Manual");

  EXPECT_EQ(error_code(op.request("net.fire", {{"transition", "nosuch"}})), code::kUnknownTransition);
  EXPECT_EQ(error_code(op.request("net.fire", {{"transition", "form"}})), code::kNotEnabled);
  EXPECT_EQ(error_code(op.request("device.execute", {{"device", "nosuch"}, {"instruction", "wave"}})),
            code::kUnknownDevice);
  EXPECT_EQ(error_code(op.request("device.execute", {{"device", "robot"}, {"instruction", "fly"}})),
            code::kUnknownInstruction);
  r = op.request("device.execute", {{"device", "robot"}, {"instruction", "pick"}, {"args", {{"at", 5}}}});
  EXPECT_EQ(error_code(r), code::kInvalidParams);
  EXPECT_EQ(r["error"]["data"]["pointer"], "/params/args/at");
  r = op.request("device.execute", {{"device", "robot"}, {"instruction", "pick"}, {"args", json::object()}});
  EXPECT_EQ(error_code(r), code::kInvalidParams);

  // The reply comes when the device finishes; wave fails on its first call.
  r = op.request("device.execute", {{"device", "robot"}, {"instruction", "wave"}});
  EXPECT_EQ(error_code(r), code::kInstructionFailed);
  json done = op.call("device.execute", {{"device", "press"}, {"instruction", "form"}, {"args", {{"force_kN", 3}}}});
  EXPECT_EQ(done["device"], "press");
  EXPECT_EQ(done["instruction"], "form");

  // Firing a task transition by hand starts its step.
  json marking = op.call("net.fire", {{"transition", "load"}});
  EXPECT_EQ(marking["places"]["raw"], 2);
  EXPECT_EQ(wait_event(watcher, "step.start", "", "load")["device"], "robot");

  st = op.call("cell.command", {{"mode", "production"}});
  EXPECT_EQ(st["mode"], "Production");
  st = op.call("cell.command", {{"command", "start"}});
  EXPECT_NE(st["commands"].size(), 0u);
  wait_event(watcher, "state", "Execute");

  // E-stop from an observer token is accepted, always.
  auto obs = daemon_->client(kObserverToken);
  st = obs.call("cell.estop", {{"reason", "test"}});
  wait_event(watcher, "estop");
  wait_event(watcher, "state", "Aborted");
  EXPECT_EQ(obs.call("cell.state")["state"], "Aborted");
  st = op.call("cell.command", {{"command", "clear"}});
  wait_event(watcher, "state", "Stopped");
  op.call("cell.command", {{"command", "reset"}});
  wait_event(watcher, "state", "Idle");
  json unsub = watcher.call("events.unsubscribe");
  EXPECT_EQ(unsub["was_subscribed"], true);
}

TEST(ApiAnonymous, ObserverWithoutTokenWhenAllowed) {
  Daemon d({"--virtual-time", "--allow-anonymous-observer"});
  auto c = d.client();
  EXPECT_EQ(c.call("server.info")["role"], "observer");
  EXPECT_EQ(c.call("cell.state")["state"], "Idle");
  EXPECT_EQ(c.request("cell.command", {{"command", "start"}})["error"]["code"], code::kForbidden);
  // Anonymous is not authenticated: e-stop needs a token.
  EXPECT_EQ(c.request("cell.estop")["error"]["code"], code::kNotAuthenticated);
}
