// The plugin loader against real shared libraries, each broken in one way, and the boundary
// that turns a throwing plugin into a device fault instead of a crash.
#include <gtest/gtest.h>

#include <cellvisor/clocks.hpp>
#include <cellvisor/server/plugin_registry.hpp>
#include <cellvisor/server/supervisor.hpp>
#include <unistd.h>

#include <filesystem>
#include <fstream>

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
  // duplicate (after good, in name order), hidden_asio, no_entry and wrong_abi are refused.
  EXPECT_EQ(errors.size(), 4u);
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
