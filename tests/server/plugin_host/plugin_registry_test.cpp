// The plugin loader against real shared libraries, each broken in one way, and the boundary
// that turns a throwing plugin into a device fault instead of a crash.
#include <gtest/gtest.h>

#include <cellvisor/clocks.hpp>
#include <cellvisor/server/plugin_registry.hpp>
#include <cellvisor/server/supervisor.hpp>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <map>

using namespace cellvisor;
using namespace cellvisor::server;

namespace {

std::string plugin(const std::string& name) {
  return std::string(TEST_PLUGIN_DIR) + "/cellvisor_test_" + name + ".so";
}

std::string error_of(PluginRegistry& r, const std::string& file) {
  try {
    r.load(file);
  } catch (const PluginError& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST(PluginRegistry, LoadsAGoodPluginAndCreatesItsDevices) {
  PluginRegistry r;
  const auto& p = r.load(plugin("good"));
  EXPECT_EQ(p.name, "test_good");
  EXPECT_EQ(p.version, "1.2.3");
  EXPECT_EQ(p.sdk_version, kSdkVersion);
  EXPECT_EQ(p.types, (std::vector<std::string>{"echo", "other"}));
  EXPECT_TRUE(r.has_type("echo"));
  EXPECT_EQ(r.plugin_of("other").name, "test_good");
  auto d = r.create("echo");
  ASSERT_TRUE(d);
  EXPECT_EQ(d->describe().type, "echo");
  // Loading the same file twice is harmless.
  EXPECT_EQ(&r.load(plugin("good")), &r.plugins().front());
}

TEST(PluginRegistry, RefusesAMissingFileNamingIt) {
  PluginRegistry r;
  EXPECT_EQ(error_of(r, "/nowhere/cellvisor_x.so"), "/nowhere/cellvisor_x.so: no such plugin file");
}

TEST(PluginRegistry, RefusesALibraryWithoutTheEntrySymbol) {
  PluginRegistry r;
  auto e = error_of(r, plugin("no_entry"));
  EXPECT_NE(e.find(plugin("no_entry") +
                   ": not a cellvisor plugin: no symbol cellvisor_plugin_descriptor"),
            std::string::npos)
      << e;
}

TEST(PluginRegistry, RefusesAnAbiMismatch) {
  PluginRegistry r;
  auto e = error_of(r, plugin("wrong_abi"));
  EXPECT_NE(e.find("ABI version " + std::to_string(kPluginAbiVersion + 1) +
                   ", this cellvisord needs " + std::to_string(kPluginAbiVersion)),
            std::string::npos)
      << e;
  EXPECT_FALSE(r.has_type("future"));
}

// ABI 5 plugins have a DeviceDescription without `model`: refused, saying so (plugin.hpp).
TEST(PluginRegistry, RefusesAnAbi5PluginSayingDeviceDescriptionChanged) {
  PluginRegistry r;
  auto e = error_of(r, plugin("abi5"));
  EXPECT_EQ(e, plugin("abi5") + ": ABI version 5, this cellvisord needs " +
                   std::to_string(kPluginAbiVersion) +
                   ": since ABI 6 DeviceDescription carries a `model` (what a viewer draws, or "
                   "null), which changes its layout; rebuild the plugin against this SDK "
                   "(docs/plugin-guide.md)");
  EXPECT_FALSE(r.has_type("abi5"));
}

// ABI 3 plugins declare no settings schema: refused, saying so (plugin.hpp, docs/plugin-guide.md).
TEST(PluginRegistry, RefusesAPluginOfTheOlderAbiSayingItDeclaresNoSettingsSchema) {
  PluginRegistry r;
  auto e = error_of(r, plugin("old_abi"));
  EXPECT_EQ(e, plugin("old_abi") + ": ABI version 3, this cellvisord needs " +
                   std::to_string(kPluginAbiVersion) +
                   ": since ABI 4 every device type declares the JSON Schema of its settings; "
                   "rebuild the plugin "
                   "against this SDK with a static settings_schema() in each device class "
                   "(docs/plugin-guide.md, \"Settings\")");
  EXPECT_FALSE(r.has_type("old"));
}

TEST(PluginRegistry, KeepsEachTypesSettingsSchemaAndInstructions) {
  PluginRegistry r;
  r.load(plugin("settings"));
  r.load(plugin("good"));
  EXPECT_EQ(r.settings_schema("settings")["required"], Json::array({"mode"}));
  EXPECT_EQ(r.type_instructions("settings")[0]["name"], "echo");
  EXPECT_TRUE(
      r.type_instructions("echo").is_null());  // EchoDevice declares none before configure()
  const Json all = r.describe_types();
  std::vector<std::string> names;
  for (const auto& t : all) names.push_back(t["type"]);
  EXPECT_EQ(names, (std::vector<std::string>{"bad_schema", "echo", "other", "settings"}));
  const Json one = r.describe_types("settings");
  ASSERT_EQ(one.size(), 1u);
  EXPECT_EQ(one[0]["plugin"], "test_settings");
  EXPECT_EQ(one[0]["settings_schema"]["properties"]["speed"]["default"], 2.5);
  EXPECT_THROW(r.describe_types("nope"), PluginError);
}

namespace {

struct Prepared {
  std::vector<Diagnostic> diagnostics;
  Json status;  // of device "d" once configured
};

Prepared prepare_device(const std::string& device) {
  PluginRegistry r;
  r.load(plugin("settings"));
  boost::asio::io_context io;
  VirtualClock clock;
  Cell cell = parse_cell(R"({"cell": "s", "devices": {"d": )" + device + R"(},
     "net": {"places": {"a": {"tokens": 1}, "b": {}},
             "transitions": {"t": {"in": {"a": 1}, "out": {"b": 1}}}, "final": [{"b": 1}]}})",
                         "s.json");
  Supervisor sup(io, clock, r, std::move(cell));
  Prepared p{sup.prepare(), Json()};
  if (p.diagnostics.empty()) p.status = sup.device_status_json("d")["status"];
  return p;
}

}  // namespace

TEST(DeviceSettings, TheLoaderFillsInDefaultsAtEveryDepthBeforeConfigure) {
  auto p = prepare_device(
      R"({"type": "settings", "mode": "fast", "limits": {"high": 5}, "description": "x"})");
  ASSERT_TRUE(p.diagnostics.empty()) << p.diagnostics[0].to_string();
  EXPECT_EQ(p.status["speed"], 2.5);
  EXPECT_EQ(p.status["limits"], (Json{{"low", -1}, {"high", 5}}));
  EXPECT_EQ(p.status["mode"], "fast");
  EXPECT_FALSE(p.status.contains("label"));  // no default: left out
  EXPECT_EQ(p.status["description"], "x");   // the common keys reach the plugin as they are
}

TEST(DeviceSettings, EveryMistakeOfADeviceIsToldAtOnceWithItsPointer) {
  auto p = prepare_device(
      R"({"type": "settings", "mode": "fsat", "speed": 11, "labl": "a", "limits": {"low": 0.5}})");
  std::map<std::string, std::string> by_pointer;
  for (const auto& d : p.diagnostics) {
    EXPECT_EQ(d.file, "s.json");
    by_pointer[d.pointer] = d.message;
  }
  EXPECT_EQ(by_pointer.size(), 4u);
  EXPECT_EQ(by_pointer["/devices/d/mode"],
            R"(must be "fast" or "careful" (not "fsat") (did you mean "fast"?))");
  EXPECT_EQ(by_pointer["/devices/d/speed"], "11 is above the maximum 10");
  EXPECT_EQ(by_pointer["/devices/d/labl"].rfind(
                R"(unknown setting "labl" (did you mean "label"?); allowed here: )", 0),
            0u)
      << by_pointer["/devices/d/labl"];
  EXPECT_EQ(by_pointer["/devices/d/limits/low"],
            "expected an integer, not a number with a fraction");
  auto missing = prepare_device(R"({"type": "settings"})");
  ASSERT_EQ(missing.diagnostics.size(), 1u);
  EXPECT_EQ(missing.diagnostics[0].to_string(),
            R"(s.json: /devices/d: missing required setting "mode" (how it works))");
}

TEST(DeviceSettings, ABadSchemaIsTheTypesFaultAndSaidSo) {
  PluginRegistry r;
  r.load(plugin("settings"));
  boost::asio::io_context io;
  VirtualClock clock;
  Supervisor sup(io, clock, r,
                 parse_cell(R"({"cell": "s", "devices": {"d": {"type": "bad_schema"}},
     "net": {"places": {"a": {"tokens": 1}, "b": {}},
             "transitions": {"t": {"in": {"a": 1}, "out": {"b": 1}}}, "final": [{"b": 1}]}})",
                            "s.json"));
  const auto ds = sup.prepare();
  ASSERT_EQ(ds.size(), 1u);
  EXPECT_EQ(ds[0].pointer, "/devices/d/type");
  EXPECT_EQ(ds[0].message.rfind("device type bad_schema declares a bad settings schema: ", 0), 0u)
      << ds[0].message;
}

TEST(PluginRegistry, RefusesAPluginWithAPrivateCopyOfAsiosThreadState) {
  PluginRegistry r;
  auto e = error_of(r, plugin("hidden_asio"));
  EXPECT_NE(e.find(plugin("hidden_asio") +
                   ": its Boost.Asio keeps a private copy of Asio's per-thread state"),
            std::string::npos)
      << e;
  EXPECT_NE(e.find("version script"), std::string::npos) << e;
  EXPECT_FALSE(r.has_type("hidden"));
  // The same source linked without the version script shares this program's Asio and loads.
  EXPECT_NO_THROW(r.load(plugin("good")));
}

TEST(PluginRegistry, RefusesADuplicateTypeNamingBothFiles) {
  PluginRegistry r;
  r.load(plugin("good"));
  auto e = error_of(r, plugin("duplicate"));
  EXPECT_NE(e.find(plugin("duplicate") + ": device type \"echo\" is already provided by "),
            std::string::npos)
      << e;
  EXPECT_NE(e.find("cellvisor_test_good.so"), std::string::npos) << e;
  EXPECT_EQ(r.plugins().size(), 1u);
}

TEST(PluginRegistry, RefusesAFileThatIsNoLibrary) {
  PluginRegistry r;
  const std::string f = ::testing::TempDir() + "/cellvisor_text.so";
  { std::ofstream(f) << "not an ELF file\n"; }
  auto e = error_of(r, f);
  EXPECT_NE(e.find(f + ": cannot load: "), std::string::npos) << e;
}

TEST(PluginRegistry, LoadDirectoriesReportsEveryRefusalAndKeepsTheGoodOnes) {
  PluginRegistry r;
  auto errors = r.load_directories({TEST_PLUGIN_DIR, "/does/not/exist"});
  EXPECT_TRUE(r.has_type("echo"));
  EXPECT_TRUE(r.has_type("throwing"));
  EXPECT_TRUE(r.has_type("settings"));
  // abi5, duplicate (after good, in name order), hidden_asio, no_entry, old_abi and wrong_abi
  // are refused.
  EXPECT_EQ(errors.size(), 6u);
}

TEST(PluginRegistry, AThrowingFactoryIsAnErrorNotACrash) {
  PluginRegistry r;
  r.load(plugin("throwing"));
  try {
    r.create("unbuildable");
    FAIL();
  } catch (const PluginError& e) {
    EXPECT_NE(
        std::string(e.what()).find("creating a \"unbuildable\" device threw: no memory for you"),
        std::string::npos);
  }
}

TEST(PluginBoundary, AnExceptionFromExecuteBecomesADeviceFault) {
  PluginRegistry r;
  r.load(plugin("throwing"));
  boost::asio::io_context io;
  VirtualClock clock;
  Cell cell = parse_cell(R"({"cell": "boom", "devices": {"d": {"type": "throwing"}},
     "net": {"places": {"a": {"tokens": 1}, "b": {}},
             "transitions": {"t": {"in": {"a": 1}, "out": {"b": 1}, "do": {"device": "d", "instruction": "explode"}}},
             "final": [{"b": 1}]}})",
                         "boom.json");
  Supervisor sup(io, clock, r, std::move(cell));
  ASSERT_TRUE(sup.prepare().empty());
  std::vector<Event> events;
  sup.subscribe([&](const Event& e) { events.push_back(e); });
  sup.bring_up();
  for (int i = 0; i < 100 && sup.state() != packml::State::Idle; ++i) io.poll_one();
  ASSERT_EQ(sup.state(), packml::State::Idle);
  ASSERT_TRUE(sup.command(packml::Command::Start).ok);
  for (int i = 0; i < 1000 && sup.state() != packml::State::Held; ++i) {
    if (io.poll_one() == 0) clock.advance();
  }
  EXPECT_EQ(sup.state(), packml::State::Held);
  EXPECT_EQ(sup.device_status_json("d")["state"], "fault");
  bool fault_event = false;
  for (const auto& e : events)
    if (e.kind == "device.fault")
      fault_event =
          e.data["message"].get<std::string>().find("servo amplifier on fire") != std::string::npos;
  EXPECT_TRUE(fault_event);
}

// A plugin folder or file anyone may write to is code anyone may run in cellvisord.
TEST(PluginRegistry, LoadDirectoriesRefusesAFolderOrFileWritableByEveryone) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::path(::testing::TempDir()) / ("cellvisor-open-plugins-" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  fs::copy_file(plugin("good"), dir / "cellvisor_copy.so");
  fs::permissions(dir, fs::perms::all);
  {
    PluginRegistry r;
    const auto errors = r.load_directories({dir});
    ASSERT_EQ(errors.size(), 1u);
    EXPECT_EQ(errors[0], dir.string() + ": the plugin folder is writable by every user; none of its plugins is loaded"
                                        " (chmod o-w " + dir.string() + ")");
    EXPECT_FALSE(r.has_type("echo"));
  }
  fs::permissions(dir, fs::perms::others_write, fs::perm_options::remove);
  fs::permissions(dir / "cellvisor_copy.so", fs::perms::others_write, fs::perm_options::add);
  {
    PluginRegistry r;
    const auto errors = r.load_directories({dir});
    ASSERT_EQ(errors.size(), 1u);
    EXPECT_NE(errors[0].find("cellvisor_copy.so: writable by every user; not loaded"), std::string::npos) << errors[0];
    EXPECT_FALSE(r.has_type("echo"));
  }
  fs::permissions(dir / "cellvisor_copy.so", fs::perms::others_write, fs::perm_options::remove);
  {
    PluginRegistry r;
    EXPECT_TRUE(r.load_directories({dir}).empty());
    EXPECT_TRUE(r.has_type("echo"));
  }
  fs::remove_all(dir);
}
