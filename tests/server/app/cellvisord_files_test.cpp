// cellvisord as a process on files an operator or an attacker could get wrong: its exit codes
// follow one rule, the tokens file and the plugin folders are refused when others could change
// them, the plugin scan says what it skipped, a cell with six mistakes reports all six in one run,
// and a device's assembly that is a FIFO or an unrelated file is refused with words.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cellvisor/server/api/tokens.hpp>
#include <filesystem>
#include <fstream>

#include "support/run.hpp"

using cellvisor::test::run;
namespace fs = std::filesystem;

namespace {

const std::string kBin = std::string(CELLVISOR_BINARY_DIR) + "/bin/cellvisord";
const std::string kDaemon = kBin + " --listen 127.0.0.1:0";
const std::string kApiCell = std::string(CELLVISOR_SOURCE_DIR) + "/tests/integration/api_cell.json";
const std::string kGoodPlugin = std::string(TEST_PLUGIN_DIR) + "/cellvisor_test_good.so";

// A cell with one device of the test plugin's "echo" type.
const char* kEchoCell = R"({"cell": "echo", "devices": {"e": {"type": "echo"}},
  "net": {"places": {"a": {"tokens": 1}, "b": {}},
          "transitions": {"t": {"in": {"a": 1}, "out": {"b": 1}, "do": {"device": "e", "instruction": "echo"}}},
          "final": [{"b": 1}]}})";

class Files : public ::testing::Test {
 protected:
  void SetUp() override {
    static int counter = 0;
    dir_ = fs::temp_directory_path() /
           ("cellvisord-files-" + std::to_string(::getpid()) + "-" + std::to_string(++counter));
    fs::create_directories(dir_);
  }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  fs::path at(const std::string& name) const { return dir_ / name; }
  std::string scratch(const std::string& name) const { return (dir_ / ("run_" + name)).string(); }
  static void write(const fs::path& p, const std::string& text) { std::ofstream(p) << text; }
  // A tokens file with one grant per line, made with `mode`.
  fs::path tokens(const std::string& lines, fs::perms mode) const {
    const fs::path p = at("tokens");
    write(p, lines);
    fs::permissions(p, mode);
    return p;
  }
  static std::string grant(const std::string& role, const std::string& token) {
    return role + " " + cellvisor::server::api::sha256_hex(token) + "\n";
  }

  fs::path dir_;
};

constexpr auto k600 = fs::perms::owner_read | fs::perms::owner_write;
constexpr auto k644 = k600 | fs::perms::group_read | fs::perms::others_read;

}  // namespace

// 0 done, 1 the run ended badly, 2 anything about the cell (its file or a file it names), 3
// anything else needed to start, 64 the command line: as docs/cellvisord.md lists them.
TEST_F(Files, ExitCodesFollowOneRule) {
  struct Case {
    std::string name, args;
    int code;
    std::string words;
  };
  write(at("missing_net.json"),
        R"({"cell": "m", "devices": {"d": {"type": "sim_device"}}, "net": {"pnml": "gone.pnml"}})");
  const std::vector<Case> cases = {
      {"no cell file", at("none.json").string(), 2, "cannot read the cell file: no such file"},
      {"no pnml", at("missing_net.json").string(), 2,
       "/net/pnml: " + at("gone.pnml").string() + ": no such file"},
      {"no bare pnml", "--check " + at("none.pnml").string(), 2,
       at("none.pnml").string() + ": no such file"},
      {"invalid cell", kApiCell + " --set '/devices/robot/on_fault=\"never\"'", 2,
       "must be \"hold\" or \"abort\""},
      {"no tokens file", kApiCell + " --tokens " + at("none").string(), 3,
       at("none").string() + ": no such file"},
      {"event log", kApiCell + " --event-log " + at("no/such/dir/events.jsonl").string(), 3,
       "cannot open event log"},
      {"export", kApiCell + " --export-pnml " + at("no/such/dir/net.pnml").string(), 3,
       "cannot write"},
      {"unknown option", kApiCell + " --frobnicate", 64, "frobnicate"},
      {"bad --param", kApiCell + " --param workpieces=many", 64, "expected NAME=INTEGER"},
  };
  for (const auto& c : cases) {
    auto r = run(kDaemon + " " + c.args, scratch("exit"));
    EXPECT_EQ(r.exit_code, c.code) << c.name << ":\n" << r.err;
    EXPECT_NE(r.err.find(c.words), std::string::npos) << c.name << ":\n" << r.err;
  }
}

TEST_F(Files, ATokensFileOthersCouldChangeIsRefused) {
  const std::string lines = grant("observer", "o-secret") + grant("admin", "a-secret");
  for (auto mode : {k600 | fs::perms::others_write, k600 | fs::perms::group_write}) {
    const fs::path t = tokens(lines, mode);
    auto r = run(kDaemon + " --check " + kApiCell + " --tokens " + t.string(), scratch("tokens_w"));
    EXPECT_EQ(r.exit_code, 3) << r.err;
    EXPECT_NE(r.err.find(t.string() + ": permissions 06"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("let others change who may log in; refusing it"), std::string::npos)
        << r.err;
  }
  // Readable by everyone: accepted with a warning (it holds digests, not tokens).
  fs::path t = tokens(lines, k644);
  auto r = run(kDaemon + " --check " + kApiCell + " --tokens " + t.string(), scratch("tokens_r"));
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("permissions 0644 let every user read the token digests"), std::string::npos)
      << r.err;
  t = tokens(lines, k600);
  r = run(kDaemon + " --check " + kApiCell + " --tokens " + t.string(), scratch("tokens_ok"));
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.err.find("--tokens"), std::string::npos) << r.err;

  // In a folder anyone may write to (and no sticky bit), the file could be swapped.
  fs::create_directories(at("open"));
  fs::permissions(at("open"), fs::perms::all);
  write(at("open/tokens"), lines);
  fs::permissions(at("open/tokens"), k600);
  r = run(kDaemon + " --check " + kApiCell + " --tokens " + at("open/tokens").string(),
          scratch("tokens_dir"));
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_NE(r.err.find("lets anyone replace the file"), std::string::npos) << r.err;

  // Owned by another user, who could change it at will.
  if (::geteuid() == 0) {
    t = tokens(lines, k600);
    ASSERT_EQ(::chown(t.c_str(), 4321, 4321), 0);
    r = run(kDaemon + " --check " + kApiCell + " --tokens " + t.string(), scratch("tokens_owner"));
    EXPECT_EQ(r.exit_code, 3) << r.err;
    EXPECT_NE(r.err.find("is owned by uid 4321"), std::string::npos) << r.err;
  }
}

TEST_F(Files, ATokenListedTwiceIsRefusedNamingBothLines) {
  const fs::path t = tokens(
      "# grants\n" + grant("observer", "same") + grant("admin", "other") + grant("admin", "same"),
      k600);
  auto r = run(kDaemon + " --check " + kApiCell + " --tokens " + t.string(), scratch("dup"));
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_NE(
      r.err.find(t.string() + ":4: this token's digest is already listed on line 2 (as observer)"),
      std::string::npos)
      << r.err;
}

TEST_F(Files, PluginFoldersAndFilesOthersCouldChangeAreNotLoaded) {
  write(at("echo.json"), kEchoCell);
  // A safe folder: loaded.
  fs::create_directories(at("plugins"));
  fs::copy_file(kGoodPlugin, at("plugins/cellvisor_test_good.so"));
  fs::permissions(at("plugins"), fs::perms::owner_all | fs::perms::group_read |
                                     fs::perms::group_exec | fs::perms::others_read |
                                     fs::perms::others_exec);
  auto r = run(
      kDaemon + " --check " + at("echo.json").string() + " --plugin-path " + at("plugins").string(),
      scratch("plugins_ok"));
  EXPECT_EQ(r.exit_code, 0) << r.err;

  // The .so writable by everyone.
  fs::permissions(at("plugins/cellvisor_test_good.so"), fs::perms::others_write,
                  fs::perm_options::add);
  r = run(
      kDaemon + " --check " + at("echo.json").string() + " --plugin-path " + at("plugins").string(),
      scratch("plugins_so"));
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("plugin refused: " + at("plugins/cellvisor_test_good.so").string() +
                       ": writable by every user; not loaded"),
            std::string::npos)
      << r.err;
  EXPECT_NE(r.err.find("no plugin provides device type \"echo\""), std::string::npos) << r.err;

  // The folder writable by everyone (the sticky bit does not help: anyone may add a file).
  fs::permissions(at("plugins/cellvisor_test_good.so"), fs::perms::others_write,
                  fs::perm_options::remove);
  fs::permissions(at("plugins"), fs::perms::all | fs::perms::sticky_bit);
  r = run(
      kDaemon + " --check " + at("echo.json").string() + " --plugin-path " + at("plugins").string(),
      scratch("plugins_dir"));
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(
      r.err.find("plugin refused: " + at("plugins").string() +
                 ": the plugin folder is writable by every user; none of its plugins is loaded"),
      std::string::npos)
      << r.err;
}

TEST_F(Files, ThePluginScanSaysWhatItSkippedAndWhy) {
  write(at("echo.json"), kEchoCell);
  fs::create_directories(at("plugins"));
  // The guide's old MODULE alternative made libconveyor2.so: a warning says how to name it.
  fs::copy_file(kGoodPlugin, at("plugins/libconveyor2.so"));
  write(at("plugins/README.txt"), "notes\n");
  const std::string missing = at("no-such-folder").string();
  auto r =
      run(kDaemon + " --check " + at("echo.json").string() + " --log-level debug --plugin-path " +
              at("plugins").string() + " --plugin-path " + missing,
          scratch("scan"));
  EXPECT_EQ(r.exit_code, 2) << r.err;  // nothing provides "echo"
  EXPECT_NE(r.err.find("[warning] plugin scan: " + at("plugins/libconveyor2.so").string() +
                       ": not loaded: plugin files are named cellvisor_<name>.so"),
            std::string::npos)
      << r.err;
  EXPECT_NE(r.err.find("[debug] plugin scan: " + at("plugins/README.txt").string() +
                       ": skipped, not a .so file"),
            std::string::npos)
      << r.err;
  EXPECT_NE(r.err.find("[warning] plugin folder " + missing + " does not exist"), std::string::npos)
      << r.err;
  // The bundled plugins are logged as loaded at debug level.
  EXPECT_NE(r.err.find("cellvisor_sim_device.so: loaded sim_device"), std::string::npos) << r.err;

  // Named as the guide now says, the same library loads and the cell checks.
  fs::rename(at("plugins/libconveyor2.so"), at("plugins/cellvisor_conveyor2.so"));
  r = run(
      kDaemon + " --check " + at("echo.json").string() + " --plugin-path " + at("plugins").string(),
      scratch("scan_ok"));
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.err.find("[warning]"), std::string::npos) << r.err;
}

// Six mistakes of six kinds: two the schema finds (an enum, a type), two of reference (a place,
// a device), one of a device's own settings and one of a binding the device does not declare.
TEST_F(Files, ACellWithSixMistakesReportsAllSixInOneRun) {
  auto r = run(kDaemon + " --check " + kApiCell +                              //
                   " --set '/devices/press/on_fault=\"pause\"'" +              // enum
                   " --set '/net/transitions/load/timeout_s=\"5\"'" +          // type
                   " --set '/net/final/0={\"dnoe\": 3}'" +                     // no place
                   " --set '/net/transitions/unload/do/device=\"robto\"'" +    // no device
                   " --set '/devices/robot/seed=-1'" +                         // device setting
                   " --set '/net/transitions/form/do/instruction=\"punch\"'",  // instruction
               scratch("six"));
  EXPECT_EQ(r.exit_code, 2) << r.err;
  const std::string file = kApiCell + ": ";
  for (const std::string line :
       {"/devices/press/on_fault: must be \"hold\" or \"abort\" (not \"pause\")",
        "/net/transitions/load/timeout_s: expected a number, not a string",
        "/net/final/0/dnoe: no place \"dnoe\" (did you mean \"done\"?)",
        "/net/transitions/unload/do/device: no device \"robto\" (did you mean \"robot\"?); the "
        "cell's devices: "
        "\"robot\", \"press\"",
        "/devices/robot/seed: -1 is below the minimum 0",
        "/net/transitions/form/do/instruction: device \"press\" (sim_device) has no instruction "
        "\"punch\"; it "
        "accepts: form"})
    EXPECT_NE(r.err.find("error: " + file + line), std::string::npos) << line << "\n" << r.err;
  EXPECT_NE(r.err.find("6 errors in " + kApiCell), std::string::npos) << r.err;
}

// A file a device names (the modular robot's assembly) goes through the same reader.
TEST_F(Files, ADevicesAssemblyThatIsAFifoOrAnUnrelatedFileIsRefusedWithWords) {
  ASSERT_EQ(::mkfifo(at("arm.fifo").c_str(), 0600), 0);
  write(at("shadow"), "root:$6$s3cr3t$hash:19000:0:99999:7:::\n");
  for (const std::string assembly : {"arm.fifo", "shadow"}) {
    write(at("robot.json"),
          R"({"cell": "r", "devices": {"arm": {"type": "modular_robot", "assembly": ")" + assembly +
              R"(", "bus": "virtual:arm", "node": 1, "simulate": true}},
      "net": {"places": {"a": {"tokens": 1}, "b": {}}, "transitions": {"t": {"in": {"a": 1}, "out": {"b": 1}}},
              "final": [{"b": 1}]}})");
    auto r = run(kDaemon + " --check " + at("robot.json").string(), scratch("assembly"));
    EXPECT_EQ(r.exit_code, 2) << r.err;
    EXPECT_NE(r.err.find("/devices/arm/assembly: "), std::string::npos) << r.err;
    if (assembly == "arm.fifo") {
      EXPECT_NE(r.err.find("is a FIFO, not a regular file"), std::string::npos) << r.err;
    }
    EXPECT_EQ(r.err.find("s3cr3t"), std::string::npos) << r.err;
    EXPECT_EQ(r.err.find("root"), std::string::npos) << r.err;
    EXPECT_EQ(r.err.find("last read"), std::string::npos) << r.err;
  }
}

// What each loaded type accepts, without a cell file: in words, and as JSON with --json.
TEST_F(Files, DescribePluginsPrintsEachTypesSettingsAndInstructionsWithoutACell) {
  auto r = run(kBin + " --describe-plugins", scratch("describe"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("sim_device (plugin sim_device "), std::string::npos) << r.out;
  EXPECT_NE(
      r.out.find(
          "    instructions  object, required: the instructions the device accepts, by name\n"),
      std::string::npos)
      << r.out;
  EXPECT_NE(r.out.find("    declared by each device's settings\n"), std::string::npos) << r.out;
  auto j = run(kBin + " --describe-plugins --json", scratch("describe_json"));
  ASSERT_EQ(j.exit_code, 0) << j.err;
  const auto types = nlohmann::json::parse(j.out);
  bool sim = false;
  for (const auto& t : types)
    if (t["type"] == "sim_device") {
      sim = true;
      EXPECT_EQ(t["settings_schema"]["properties"]["seed"]["minimum"], 0);
    }
  EXPECT_TRUE(sim) << j.out;
  // Without --describe-plugins the cell file is still required.
  EXPECT_EQ(run(kBin, scratch("no_cell")).exit_code, 64);
}
