// The bundled plugins' settings schemas as the loader applies them: one cell with a device of
// every bundled type, each given one mistake of a class, and every mistake of the cell reported
// in one prepare(), located and in the schema's words. And docs/plugins.md's settings tables
// against the schemas, both ways.
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>

#include "plugin_cell.hpp"

using namespace plugintest;

namespace {

// A valid cell with a device of each bundled type; `mistakes` changes it before it is loaded:
// set a member (a value) or remove one (null) at a JSON pointer.
std::vector<Diagnostic> prepare(const std::vector<std::pair<std::string, Json>>& mistakes) {
  Json cell = {
      {"cell", "settings-test"},
      {"frames", {{"fixture.pick", {{"xyz", {0.55, -0.35, 0.12}}, {"rpy", {0, 3.14159265, 0}}}}}},
      {"devices",
       {{"stage",
         {{"type", "linear_stage"},
          {"bus", "virtual:settings-stage"},
          {"stroke_mm", 1500},
          {"simulate", true}}},
        {"robot",
         {{"type", "modular_robot"},
          {"assembly", "assemblies/serial7.json"},
          {"bus", "virtual:settings-robot"},
          {"simulate", true}}},
        {"press", {{"type", "sim_device"}, {"instructions", {{"close", {{"duration_s", 1}}}}}}},
        {"sensor", {{"type", "dds_sensor"}, {"topic", "cell/sensors"}}}}},
      {"net",
       {{"places", {{"a", {{"tokens", 1}}}, {"b", Json::object()}}},
        {"transitions",
         {{"go",
           {{"in", {{"a", 1}}},
            {"out", {{"b", 1}}},
            {"do", {{"device", "press"}, {"instruction", "close"}}}}}}},
        {"final", {{{"b", 1}}}}}}};
  for (const auto& [pointer, value] : mistakes) {
    const Json::json_pointer p(pointer);
    if (value.is_null())
      cell[p.parent_pointer()].erase(p.back());
    else
      cell[p] = value;
  }
  PluginCell c(cell.dump());
  return c.diagnostics;
}

std::map<std::string, std::string> by_pointer(const std::vector<Diagnostic>& ds) {
  std::map<std::string, std::string> out;
  for (const auto& d : ds) out[d.pointer] = d.message;
  return out;
}

// The devices whose settings are right are configured; the dds_sensor then refuses virtual time.
// Leaves out that one refusal so what is left is the schema's.
std::map<std::string, std::string> settings_mistakes(
    const std::vector<std::pair<std::string, Json>>& mistakes) {
  auto out = by_pointer(prepare(mistakes));
  if (auto it = out.find("/devices/sensor/topic");
      it != out.end() && contains(it->second, "real time"))
    out.erase(it);
  return out;
}

}  // namespace

TEST(PluginSettings, ACellWithoutMistakesConfiguresEveryDeviceButTheSensorInVirtualTime) {
  const auto ds = by_pointer(prepare({}));
  ASSERT_EQ(ds.size(), 1u) << ds.begin()->first << ": " << ds.begin()->second;
  EXPECT_EQ(ds.begin()->second,
            "a dds_sensor reads a real DDS network, which only runs in real time");
}

TEST(PluginSettings, UnknownSettingsOfEveryPluginAreToldAtOnceWithTheClosestName) {
  const auto ds = settings_mistakes({{"/devices/stage/velocty_mm_s", 300},
                                     {"/devices/robot/sync_hzz", 100},
                                     {"/devices/robot/shift", {{"att", "fixture.pick"}}},
                                     {"/devices/press/sede", 3},
                                     {"/devices/press/instructions/close/emitt", "closed"},
                                     {"/devices/sensor/treshold", 0.2}});
  ASSERT_EQ(ds.size(), 6u);
  const std::map<std::string, std::string> expected = {
      {"/devices/stage/velocty_mm_s",
       R"(unknown setting "velocty_mm_s" (did you mean "velocity_mm_s"?))"},
      {"/devices/robot/sync_hzz", R"(unknown setting "sync_hzz" (did you mean "sync_hz"?))"},
      {"/devices/robot/shift/att", R"(unknown setting "att" (did you mean "at"?))"},
      {"/devices/press/sede", R"(unknown setting "sede" (did you mean "seed"?))"},
      {"/devices/press/instructions/close/emitt",
       R"(unknown setting "emitt" (did you mean "emit"?))"},
      {"/devices/sensor/treshold", R"(unknown setting "treshold" (did you mean "threshold"?))"}};
  for (const auto& [pointer, start] : expected) {
    ASSERT_TRUE(ds.contains(pointer)) << pointer;
    EXPECT_EQ(ds.at(pointer).rfind(start + "; allowed here: ", 0), 0u)
        << pointer << ": " << ds.at(pointer);
  }
  // The keys every device has are allowed, and named, beside the plugin's own.
  EXPECT_TRUE(contains(ds.at("/devices/stage/velocty_mm_s"), R"("on_fault")"));
}

TEST(PluginSettings, WrongTypesOfEveryPluginAreToldAtOnce) {
  const auto ds = settings_mistakes({{"/devices/stage/stroke_mm", "1500"},
                                     {"/devices/robot/simulate", "yes"},
                                     {"/devices/press/seed", 1.5},
                                     {"/devices/press/instructions/close/duration_s", "1 s"},
                                     {"/devices/sensor/domain", "0"}});
  EXPECT_EQ(ds, (std::map<std::string, std::string>{
                    {"/devices/stage/stroke_mm", "expected a number, not a string"},
                    {"/devices/robot/simulate", "expected true or false, not a string"},
                    {"/devices/press/seed", "expected an integer, not a number with a fraction"},
                    {"/devices/press/instructions/close/duration_s",
                     "expected a number or an object, not a string"},
                    {"/devices/sensor/domain", "expected an integer, not a string"}}));
}

TEST(PluginSettings, ValuesOutOfRangeOfEveryPluginAreToldAtOnce) {
  const auto ds = settings_mistakes({{"/devices/stage/stroke_mm", 2'000'000},
                                     {"/devices/stage/node", 200},
                                     {"/devices/robot/sync_hz", 2000},
                                     {"/devices/robot/velocity_scale", 0},
                                     {"/devices/press/instructions/close/failure_rate", 1.5},
                                     {"/devices/sensor/max_silence_s", -1}});
  EXPECT_EQ(ds,
            (std::map<std::string, std::string>{
                {"/devices/stage/stroke_mm", "2000000 is above the maximum 1000000"},
                {"/devices/stage/node", "200 is above the maximum 127"},
                {"/devices/robot/sync_hz", "2000 is above the maximum 1000"},
                {"/devices/robot/velocity_scale", "0 is not above 0"},
                {"/devices/press/instructions/close/failure_rate", "1.5 is above the maximum 1"},
                {"/devices/sensor/max_silence_s", "-1 is below the minimum 0"}}));
}

TEST(PluginSettings, MissingRequiredSettingsOfEveryPluginAreToldAtOnce) {
  const auto ds = settings_mistakes({{"/devices/stage/stroke_mm", nullptr},
                                     {"/devices/robot/assembly", nullptr},
                                     {"/devices/press/instructions/close/duration_s", nullptr},
                                     {"/devices/sensor/topic", nullptr}});
  EXPECT_EQ(
      ds,
      (std::map<std::string, std::string>{
          {"/devices/stage", R"(missing required setting "stroke_mm" (the travel in mm, from 0))"},
          {"/devices/robot",
           R"(missing required setting "assembly" (the robot's assembly JSON, relative to the cell file))"},
          {"/devices/press/instructions/close",
           R"(missing required setting "duration_s" (seconds, or {"min", "max"} for a uniformly random duration))"},
          {"/devices/sensor",
           R"(missing required setting "topic" (the DDS topic the readings come on))"}}));
}

// The bundled plugins' settings have no enum of their own; the enum every device has, on_fault,
// is the cell schema's, told once per device (not again by the settings check), beside a bad
// enum in an instruction's arguments.
TEST(PluginSettings, BadEnumsOfEveryDeviceAreToldAtOnce) {
  std::vector<std::pair<std::string, Json>> mistakes;
  for (const char* d : {"stage", "robot", "press", "sensor"})
    mistakes.emplace_back(std::string("/devices/") + d + "/on_fault", "hodl");
  mistakes.emplace_back("/devices/stage/stations", Json{{"load", 0}, {"unload", 1500}});
  mistakes.emplace_back(
      "/net/transitions/go/do",
      Json{{"device", "stage"}, {"instruction", "move"}, {"args", {{"to", "lod"}}}});
  // A cell schema mistake stops parse_cell: inspect the draft as cellvisord --check does.
  const std::string file = std::string(CELLVISOR_SOURCE_DIR) + "/cells/test.json";
  std::vector<Diagnostic> ds;
  {
    Json doc = {
        {"cell", "settings-test"},
        {"devices",
         {{"stage",
           {{"type", "linear_stage"},
            {"bus", "virtual:enum-stage"},
            {"stroke_mm", 1500},
            {"simulate", true}}},
          {"robot",
           {{"type", "modular_robot"},
            {"assembly", "assemblies/serial7.json"},
            {"bus", "virtual:enum-robot"},
            {"simulate", true}}},
          {"press", {{"type", "sim_device"}, {"instructions", {{"close", {{"duration_s", 1}}}}}}},
          {"sensor", {{"type", "dds_sensor"}, {"topic", "cell/sensors"}}}}},
        {"net",
         {{"places", {{"a", {{"tokens", 1}}}, {"b", Json::object()}}},
          {"transitions", {{"go", {{"in", {{"a", 1}}}, {"out", {{"b", 1}}}}}}},
          {"final", {{{"b", 1}}}}}}};
    for (const auto& [pointer, value] : mistakes) doc[Json::json_pointer(pointer)] = value;
    CellDraft draft = inspect_cell(doc.dump(), file);
    ds = draft.diagnostics;
    PluginRegistry plugins;
    for (const char* p : {"linear_stage", "modular_robot", "sim_device", "dds_sensor"})
      plugins.load(plugin_file(p));
    boost::asio::io_context io;
    VirtualClock clock;
    Supervisor probe(io, clock, plugins, std::move(draft.cell));
    for (auto& d : probe.prepare()) ds.push_back(std::move(d));
  }
  auto got = by_pointer(ds);
  got.erase("/devices/sensor/topic");  // virtual time
  EXPECT_EQ(
      got,
      (std::map<std::string, std::string>{
          {"/devices/stage/on_fault",
           R"(must be "hold" or "abort" (not "hodl") (did you mean "hold"?))"},
          {"/devices/robot/on_fault",
           R"(must be "hold" or "abort" (not "hodl") (did you mean "hold"?))"},
          {"/devices/press/on_fault",
           R"(must be "hold" or "abort" (not "hodl") (did you mean "hold"?))"},
          {"/devices/sensor/on_fault",
           R"(must be "hold" or "abort" (not "hodl") (did you mean "hold"?))"},
          {"/net/transitions/go/do/args/to",
           R"(argument of stage.move: must be "load" or "unload" (not "lod") (did you mean "load"?))"}}));
}

namespace {

// The settings named in the first column of each "| setting | default | meaning |" table of a
// docs/plugins.md section ("## `linear_stage`", "## What the CANopen plugins share").
std::map<std::string, std::set<std::string>> documented_settings() {
  std::ifstream in(std::string(CELLVISOR_SOURCE_DIR) + "/docs/plugins.md");
  std::map<std::string, std::set<std::string>> out;
  std::string section, line;
  bool in_table = false;
  const std::regex heading(R"(^## (?:`([a-z_]+)`|(What the CANopen plugins share)))");
  const std::regex name("`([a-z0-9_]+)`");
  while (std::getline(in, line)) {
    std::smatch m;
    if (std::regex_search(line, m, heading)) {
      section = m[1].matched ? m[1].str() : "canopen";
      in_table = false;
      continue;
    }
    if (line.rfind("| setting |", 0) == 0) {
      in_table = true;
      continue;
    }
    if (!in_table || line.rfind("|---", 0) == 0) continue;
    if (line.rfind("|", 0) != 0) {
      in_table = false;
      continue;
    }
    const std::string first = line.substr(1, line.find('|', 1) - 1);
    for (std::sregex_iterator it(first.begin(), first.end(), name), end; it != end; ++it)
      out[section].insert((*it)[1].str());
  }
  return out;
}

std::set<std::string> schema_settings(const PluginRegistry& plugins, const std::string& type) {
  std::set<std::string> out;
  for (auto& [k, v] : plugins.settings_schema(type)["properties"].items()) out.insert(k);
  return out;
}

}  // namespace

TEST(PluginSettings, TheSettingsTablesOfDocsPluginsMdAreTheSchemasSettings) {
  PluginRegistry plugins;
  for (const char* p : {"linear_stage", "modular_robot", "sim_device", "dds_sensor"})
    plugins.load(plugin_file(p));
  const auto docs = documented_settings();
  ASSERT_TRUE(docs.contains("canopen"));
  for (const std::string type : {"linear_stage", "modular_robot", "dds_sensor", "sim_device"}) {
    ASSERT_TRUE(docs.contains(type)) << "docs/plugins.md has no settings table for " << type;
    std::set<std::string> documented = docs.at(type);
    if (type == "linear_stage" || type == "modular_robot")
      documented.insert(docs.at("canopen").begin(), docs.at("canopen").end());
    const auto declared = schema_settings(plugins, type);
    for (const auto& s : documented)
      EXPECT_TRUE(declared.contains(s)) << "docs/plugins.md documents " << type << " setting " << s
                                        << ", which its schema does not declare";
    for (const auto& s : declared)
      EXPECT_TRUE(documented.contains(s))
          << type << " declares setting " << s << ", which docs/plugins.md does not document";
  }
}
