// dds_sensor from its shared library in the supervisor, in real time, with readings on real DDS
// traffic: published by the device's own simulation, by cellvisor-dds in another process, and
// (the last test) driving an event transition of cellvisord, itself a separate process.
#include "plugin_cell.hpp"
#include "support/run.hpp"

#include <unistd.h>

#include <nlohmann/json.hpp>

using namespace plugintest;

namespace {

// A domain and topic of this test alone, so tests running at once never hear each other.
int test_domain() { return 100 + int(::getpid() % 120); }
std::string test_topic(const std::string& suffix) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  return std::string("cellvisor_test/") + info->name() + "/" + suffix;
}

const std::string kTool = std::string(CELLVISOR_BINARY_DIR) + "/bin/cellvisor-dds";

std::string sensor_cell(const std::string& eye) {
  return R"({"cell": "dds", "devices": {"eye": )" + eye + R"(},
    "net": {"places": {"a": {"tokens": 1}, "b": {}},
            "transitions": {"t": {"in": {"a": 1}, "out": {"b": 1}, "when": {"device": "eye", "event": "part_seen"}}},
            "final": [{"b": 1}]}})";
}

std::string eye_config(const std::string& topic, const std::string& extra) {
  return R"({"type": "dds_sensor", "topic": ")" + topic + R"(", "domain": )" + std::to_string(test_domain()) +
         R"(, "sensor": "cam1", "threshold": 0.5, "rising": "part_seen", "falling": "part_gone")" + extra + "}";
}

std::vector<Json> device_events(const PluginCell& cell) {
  std::vector<Json> out;
  for (const auto& e : cell.of_kind("device.event")) out.push_back(e.data);
  return out;
}

}  // namespace

TEST(DdsSensor, ItsSimulatedReadingsCrossTheThresholdAsEvents) {
  PluginCell cell(sensor_cell(eye_config(test_topic("sim"), R"(, "simulate": {"period_ms": 40, "values": [0, 0, 1, 1, 0]})")),
                  std::string(CELLVISOR_SOURCE_DIR) + "/cells/test.json", true);
  ASSERT_TRUE(cell.diagnostics.empty()) << cell.diagnostics[0].message;
  cell.bring_up_manual();
  ASSERT_TRUE(cell.run_until([&] { return cell.status("eye")["readings"].get<int>() >= 11; }, 20s))
      << cell.status("eye").dump();
  // Readings 1..11 cycle 0 0 1 1 0: rising at 3 and 8, falling at 5 and 10.
  std::vector<std::pair<std::string, std::uint32_t>> seen;
  for (const auto& e : device_events(cell)) {
    EXPECT_EQ(e["device"], "eye");
    EXPECT_EQ(e["data"]["sensor"], "cam1");
    seen.emplace_back(e["event"].get<std::string>(), e["data"]["sequence"].get<std::uint32_t>());
  }
  ASSERT_GE(seen.size(), 4u);
  const std::vector<std::pair<std::string, std::uint32_t>> want = {
      {"part_seen", 3}, {"part_gone", 5}, {"part_seen", 8}, {"part_gone", 10}};
  EXPECT_EQ(std::vector(seen.begin(), seen.begin() + 4), want);

  auto up = cell.execute("eye", "wait_until", {{"above", 0.5}, {"timeout_s", 5}}, 10s);
  ASSERT_TRUE(up.ok) << up.code << ": " << up.message;
  EXPECT_EQ(up.result["value"], 1.0);
  auto any = cell.execute("eye", "read", Json::object(), 10s);
  ASSERT_TRUE(any.ok) << any.code << ": " << any.message;
  EXPECT_GT(any.result["sequence"].get<std::uint32_t>(), up.result["sequence"].get<std::uint32_t>());
  auto never = cell.execute("eye", "wait_until", {{"above", 5}, {"timeout_s", 0.3}}, 10s);
  EXPECT_FALSE(never.ok);
  EXPECT_EQ(never.code, "timeout");
  EXPECT_NE(never.message.find("within 0.3 s"), std::string::npos) << never.message;
  EXPECT_EQ(cell.status("eye")["writers_matched"], 1);
}

TEST(DdsSensor, ReadsAnotherProcessAndFaultsWhenItFallsSilent) {
  const std::string topic = test_topic("pub");
  // The silence is counted from activation, so it is long enough for another process's
  // discovery on a busy machine.
  PluginCell cell(sensor_cell(eye_config(topic, R"(, "max_silence_s": 8)")),
                  std::string(CELLVISOR_SOURCE_DIR) + "/cells/test.json", true);
  ASSERT_TRUE(cell.diagnostics.empty()) << cell.diagnostics[0].message;
  cell.bring_up_manual();
  auto waiting = cell.start("eye", "wait_until", {{"above", 2.0}});
  // cellvisor-dds blocks until the reader matches, so each process runs beside the loop here.
  auto publish = [&](const std::string& sensor, const std::string& values) {
    const std::string scratch = ::testing::TempDir() + "/dds_pub_" + sensor;
    std::remove((scratch + ".out").c_str());
    const std::string cmd = kTool + " --domain " + std::to_string(test_domain()) + " pub " + topic +
                            " --period-ms 20 --unit mm --quantity distance --wait-ms 20000 --sensor " + sensor + " " +
                            values + " > " + scratch + ".out 2> " + scratch + ".err &";
    EXPECT_EQ(std::system(cmd.c_str()), 0);
    const bool done = cell.run_until(
        [&] { return test::read_file(scratch + ".out").find("published") != std::string::npos; }, 30s);
    EXPECT_TRUE(done) << sensor << ": " << test::read_file(scratch + ".err");
    return test::read_file(scratch + ".out");
  };
  // Readings of another sensor on the same topic are not this device's.
  EXPECT_EQ(publish("cam2", "9 9"), "cellvisor-dds: 2 reading(s) of cam2 published on \"" + topic + "\" to 1 reader(s)\n");
  EXPECT_EQ(publish("cam1", "1 2.5 1"), "cellvisor-dds: 3 reading(s) of cam1 published on \"" + topic + "\" to 1 reader(s)\n");
  ASSERT_TRUE(cell.run_until([&] { return waiting->has_value(); }, 10s));
  ASSERT_TRUE((*waiting)->ok) << (*waiting)->code << ": " << (*waiting)->message;
  EXPECT_EQ((*waiting)->result["value"], 2.5);
  EXPECT_EQ((*waiting)->result["sensor"], "cam1");
  EXPECT_EQ((*waiting)->result["unit"], "mm");
  EXPECT_EQ((*waiting)->result["quantity"], "distance");
  EXPECT_EQ((*waiting)->result["sequence"], 2);
  // Every reading was acknowledged before cellvisor-dds said so: cam1's three, none of cam2's.
  cell.run_for(100ms);
  EXPECT_EQ(cell.status("eye")["readings"], 3) << cell.status("eye").dump();
  EXPECT_EQ(cell.status("eye")["last"]["value"], 1.0);
  EXPECT_TRUE(cell.of_kind("device.fault").empty());

  // No reading for max_silence_s: a device fault.
  ASSERT_TRUE(cell.run_until([&] { return !cell.of_kind("device.fault").empty(); }, 15s));
  const auto fault = cell.of_kind("device.fault").front().data;
  EXPECT_EQ(fault["device"], "eye");
  EXPECT_NE(fault.dump().find("sensor_silent"), std::string::npos) << fault.dump();
  EXPECT_NE(fault.dump().find("no reading of cam1 on \\\"" + topic + "\\\" for 8 s"), std::string::npos) << fault.dump();
}

TEST(DdsSensor, ConfigurationErrorsAreLocated) {
  auto first_error = [](const std::string& eye, bool real_time) {
    PluginCell cell(sensor_cell(eye), std::string(CELLVISOR_SOURCE_DIR) + "/cells/test.json", real_time);
    return cell.diagnostics.empty() ? std::string("(none)") : cell.diagnostics[0].pointer + ": " + cell.diagnostics[0].message;
  };
  EXPECT_NE(first_error(eye_config("t", ""), false).find("/devices/eye/topic: a dds_sensor reads a real DDS network"),
            std::string::npos);
  EXPECT_NE(first_error(eye_config("has space", ""), true).find("/devices/eye/topic: a topic name has no white space"),
            std::string::npos);
  EXPECT_NE(first_error(eye_config("t", R"(, "colour": 1)"), true).find("/devices/eye/colour"), std::string::npos);
  EXPECT_NE(first_error(eye_config("t", R"(, "simulate": {"values": []})"), true).find("/devices/eye/simulate/values"),
            std::string::npos);
  EXPECT_NE(first_error(R"({"type": "dds_sensor", "topic": "t", "domain": 300, "rising": "part_seen"})", true)
                .find("/devices/eye/domain"),
            std::string::npos);
}

TEST(DdsSensor, ReadingsFromAnotherProcessFireCellvisordsEventTransitions) {
  const std::string topic = test_topic("cell");
  const std::string dir = ::testing::TempDir() + "/dds_cell_" + std::to_string(::getpid());
  std::filesystem::create_directories(dir);
  const Json cell = {
      {"cell", "dds-events"},
      {"devices",
       {{"eye", Json::parse(eye_config(topic, ""))},
        {"arm", {{"type", "sim_device"}, {"instructions", {{"pick", {{"duration_s", 0.05}}}}}}}}},
      {"net",
       {{"places", {{"waiting", {{"tokens", 2}}}, {"seen", Json::object()}, {"done", Json::object()}}},
        {"transitions",
         {{"see", {{"in", {{"waiting", 1}}}, {"out", {{"seen", 1}}}, {"when", {{"device", "eye"}, {"event", "part_seen"}}}}},
          {"pick", {{"in", {{"seen", 1}}}, {"out", {{"done", 1}}}, {"do", {{"device", "arm"}, {"instruction", "pick"}}}}}}},
        {"final", Json::array({{{"done", 2}}})}}}};
  std::ofstream(dir + "/cell.json") << cell.dump(2);
  const std::string log = dir + "/events.jsonl";
  // timeout: a cellvisord that never completes does not outlive the test. --allow-unsound: the
  // cell depends on the sensor's events, which the analysis cannot promise.
  const std::string daemon =
      "timeout 60 " + std::string(CELLVISOR_BINARY_DIR) + "/bin/cellvisord " + dir +
      "/cell.json --allow-unsound --listen 127.0.0.1:0 --autostart --exit-when-complete "
      "--log-level warn "
      "--event-log " +
      log + " > " + dir + "/daemon.out 2> " + dir + "/daemon.err &";
  ASSERT_EQ(std::system(daemon.c_str()), 0);
  // Two parts pass the sensor; cellvisor-dds waits until cellvisord's reader matches.
  auto r = test::run(kTool + " --domain " + std::to_string(test_domain()) + " pub " + topic +
                         " --sensor cam1 --period-ms 100 --wait-ms 20000 0 1 0 1 0",
                     dir + "/pub");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::vector<Json> events;
  bool complete = false;
  for (int i = 0; i < 200 && !complete; ++i) {
    std::this_thread::sleep_for(100ms);
    events = test::read_json_lines(log);
    for (const auto& e : events) complete = complete || (e["kind"] == "state" && e.value("state", "") == "Complete");
  }
  ASSERT_TRUE(complete) << test::read_file(dir + "/daemon.err");
  int seen = 0, fired = 0;
  for (const auto& e : events) {
    if (e["kind"] == "device.event" && e["event"] == "part_seen") ++seen;
    if (e["kind"] == "fire" && e["transition"] == "see") ++fired;
  }
  EXPECT_EQ(seen, 2);
  EXPECT_EQ(fired, 2);
  std::filesystem::remove_all(dir);
}
