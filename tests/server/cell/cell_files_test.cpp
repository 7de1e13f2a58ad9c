// The files a cell names, read as hostile input: only regular files under the size limit, read
// without blocking, symlinks kept inside the cell's folder, and errors that never quote what an
// unrelated file holds. Real files, FIFOs and devices in a scratch folder.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cellvisor/files.hpp>
#include <cellvisor/server/cell.hpp>
#include <filesystem>
#include <fstream>
#include <map>

using namespace cellvisor;
using namespace cellvisor::server;
namespace fs = std::filesystem;

namespace {

const char* kPnml = R"(<?xml version="1.0"?>
<pnml xmlns="http://www.pnml.org/version-2009/grammar/pnml">
  <net id="n" type="http://www.pnml.org/version-2009/grammar/ptnet"><page id="p">
    <place id="a"><initialMarking><text>1</text></initialMarking></place>
    <place id="b"/>
    <transition id="t"/>
    <arc id="x" source="a" target="t"/><arc id="y" source="t" target="b"/>
  </page></net>
</pnml>
)";

// A secret-looking first line, as /etc/shadow has: no message may quote any of it.
const char* kUnrelated = "root:$6$s3cr3t$hash:19000:0:99999:7:::\n";

class CellFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    static int counter = 0;
    root_ = fs::temp_directory_path() / ("cellvisor-cell-files-" + std::to_string(::getpid()) +
                                         "-" + std::to_string(++counter));
    fs::create_directories(root_ / "cell" / "nets");
    fs::create_directories(root_ / "elsewhere");
  }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(root_, ec);
  }
  fs::path dir() const { return root_ / "cell"; }
  fs::path outside() const { return root_ / "elsewhere"; }
  static void write(const fs::path& p, const std::string& text) { std::ofstream(p) << text; }

  // The diagnostics of a cell whose net comes from `pnml`, or none if it loads.
  std::vector<Diagnostic> pnml_errors(const std::string& pnml) {
    const std::string cell =
        R"({"cell": "f", "devices": {"d": {"type": "x"}}, "net": {"pnml": ")" + pnml + R"("}})";
    write(dir() / "cell.json", cell);
    try {
      load_cell(dir() / "cell.json");
    } catch (const CellError& e) {
      return e.diagnostics();
    }
    return {};
  }
  static std::string text_of(const std::vector<Diagnostic>& ds) {
    std::string s;
    for (const auto& d : ds) s += d.to_string() + "\n";
    return s;
  }

  fs::path root_;
};

}  // namespace

TEST_F(CellFiles, ReadInputFileTakesOnlyRegularFilesUnderTheLimit) {
  write(dir() / "ok.txt", "hello");
  EXPECT_EQ(read_input_file(dir() / "ok.txt"), "hello");
  EXPECT_EQ(read_input_file(dir() / "ok.txt", 5), "hello");
  auto reason = [](const fs::path& p, std::uintmax_t limit = kMaxInputFileBytes) -> std::string {
    try {
      read_input_file(p, limit);
    } catch (const InputFileError& e) {
      EXPECT_EQ(std::string(e.what()), p.string() + ": " + e.reason());
      return e.reason();
    }
    return "read";
  };
  EXPECT_EQ(reason(dir() / "ok.txt", 4), "is larger than the limit of 4 bytes");
  EXPECT_EQ(reason("/dev/zero"), "is a character device, not a regular file");
  EXPECT_EQ(reason(dir()), "is a directory, not a regular file");
  EXPECT_EQ(reason(dir() / "none"), "no such file");
  // A FIFO without a writer: refused at once instead of waiting for one.
  ASSERT_EQ(::mkfifo((dir() / "fifo").c_str(), 0600), 0);
  EXPECT_EQ(reason(dir() / "fifo"), "is a FIFO, not a regular file");
  // A sparse file of 1 GiB is refused before a byte of it is read.
  { std::ofstream(dir() / "huge.json"); }
  fs::resize_file(dir() / "huge.json", std::uintmax_t{1} << 30);
  EXPECT_EQ(reason(dir() / "huge.json"),
            "is larger than the limit of " + std::to_string(kMaxInputFileBytes) + " bytes");
}

TEST_F(CellFiles, TheCellFileItselfMustBeARegularFile) {
  ASSERT_EQ(::mkfifo((dir() / "cell.fifo").c_str(), 0600), 0);
  for (const fs::path& p : {dir() / "cell.fifo", fs::path("/dev/zero")}) {
    try {
      load_cell(p);
      ADD_FAILURE() << p;
    } catch (const CellError& e) {
      ASSERT_EQ(e.diagnostics().size(), 1u);
      EXPECT_NE(e.diagnostics()[0].message.find("cannot read the cell file: is a "),
                std::string::npos)
          << e.what();
      EXPECT_NE(e.diagnostics()[0].message.find(", not a regular file"), std::string::npos)
          << e.what();
    }
  }
}

TEST_F(CellFiles, APnmlNetThatIsNoRegularFileIsRefusedWithWords) {
  ASSERT_EQ(::mkfifo((dir() / "net.fifo").c_str(), 0600), 0);
  auto ds = pnml_errors("net.fifo");
  ASSERT_EQ(ds.size(), 1u) << text_of(ds);
  EXPECT_EQ(ds[0].pointer, "/net/pnml");
  EXPECT_EQ(ds[0].message, (dir() / "net.fifo").string() + ": is a FIFO, not a regular file");

  ds = pnml_errors("/dev/zero");
  ASSERT_EQ(ds.size(), 1u) << text_of(ds);
  EXPECT_EQ(ds[0].message, "/dev/zero: is a character device, not a regular file");

  { std::ofstream(dir() / "big.pnml"); }
  fs::resize_file(dir() / "big.pnml", kMaxInputFileBytes + 1);
  ds = pnml_errors("big.pnml");
  ASSERT_EQ(ds.size(), 1u) << text_of(ds);
  EXPECT_NE(ds[0].message.find("is larger than the limit of"), std::string::npos) << text_of(ds);
}

TEST_F(CellFiles, SymlinksMayPointInsideTheCellsFolderOnly) {
  write(dir() / "nets" / "real.pnml", kPnml);
  write(outside() / "other.pnml", kPnml);
  fs::create_symlink("nets/real.pnml", dir() / "inside.pnml");
  fs::create_symlink(outside() / "other.pnml", dir() / "out.pnml");
  fs::create_symlink(outside(), dir() / "linked_folder");
  fs::create_symlink("/dev/zero", dir() / "zero.pnml");

  EXPECT_TRUE(pnml_errors("inside.pnml").empty()) << text_of(pnml_errors("inside.pnml"));
  EXPECT_TRUE(pnml_errors("nets/real.pnml").empty());
  // A path written out to elsewhere, with no symlink on the way, is used as written.
  EXPECT_TRUE(pnml_errors("../elsewhere/other.pnml").empty())
      << text_of(pnml_errors("../elsewhere/other.pnml"));
  EXPECT_TRUE(pnml_errors((outside() / "other.pnml").string()).empty());

  for (const std::string named : {"out.pnml", "linked_folder/other.pnml", "zero.pnml"}) {
    auto ds = pnml_errors(named);
    ASSERT_EQ(ds.size(), 1u) << named << "\n" << text_of(ds);
    EXPECT_EQ(ds[0].pointer, "/net/pnml");
    EXPECT_NE(ds[0].message.find((dir() / named).string() + ": leads through a symlink to "),
              std::string::npos)
        << ds[0].message;
    EXPECT_NE(ds[0].message.find("outside the cell's folder " + fs::canonical(dir()).string()),
              std::string::npos)
        << ds[0].message;
  }

  // What a device's resolve_path() gives a plugin goes through the same check.
  Cell c;
  c.file = dir() / "cell.json";
  EXPECT_EQ(c.resolve("nets/real.pnml"), dir() / "nets/real.pnml");
  EXPECT_THROW(c.resolve("out.pnml"), InputFileError);
}

TEST_F(CellFiles, AnUnrelatedFileIsNeverQuoted) {
  write(dir() / "shadow", kUnrelated);
  auto check = [&](const std::vector<Diagnostic>& ds) {
    ASSERT_FALSE(ds.empty());
    const std::string all = text_of(ds);
    EXPECT_EQ(all.find("root"), std::string::npos) << all;
    EXPECT_EQ(all.find("s3cr3t"), std::string::npos) << all;
    EXPECT_EQ(all.find("last read"), std::string::npos) << all;
    EXPECT_EQ(all.find("'r'"), std::string::npos) << all;
  };
  // As the cell file...
  try {
    load_cell(dir() / "shadow");
    ADD_FAILURE();
  } catch (const CellError& e) {
    check(e.diagnostics());
    EXPECT_NE(e.diagnostics()[0].message.find("not valid JSON (line 1, column 1)"),
              std::string::npos)
        << e.what();
  }
  // ...and as the net it names.
  check(pnml_errors("shadow"));
  // A file nobody may read (as root, permissions do not stop the read; the content is still
  // not quoted, see above).
  write(dir() / "locked.pnml", kPnml);
  fs::permissions(dir() / "locked.pnml", fs::perms::none);
  if (::geteuid() != 0) {
    auto ds = pnml_errors("locked.pnml");
    ASSERT_EQ(ds.size(), 1u);
    EXPECT_NE(ds[0].message.find("cannot open: Permission denied"), std::string::npos)
        << ds[0].message;
  }
}

// Item by item, what the loader alone can see (the devices' own checks are cellvisord's, see
// cellvisord_run_test): every independent mistake in one run, each saying what would be valid.
TEST(CellLoaderAllErrors, ReportsEveryIndependentMistakeInOneRunAndWhatWouldBeValid) {
  const std::string text = R"({"cell": "t",
    "devices": {"robot2": {"type": "sim_device", "on_fault": "pause"}, "press": {"type": "sim_device"}},
    "net": {"places": {"raw": {"tokens": 2}, "done": {}, "big": {"tokens": 4294967296}},
            "transitions": {
              "load": {"in": {"raw": 1}, "out": {"done": 1}, "timeout_s": "5",
                       "do": {"device": "robto2", "instruction": "pick"}},
              "press": {"in": {"raw": 1}, "out": {"dnoe": 1}, "do": {"device": "press", "instruction": "form"},
                        "timout_s": 3}},
            "final": [{"done": 2}]}})";
  CellDraft draft = inspect_cell(text, "cells/six.json");
  EXPECT_TRUE(draft.checkable);
  std::map<std::string, std::string> by_pointer;
  std::string all;
  for (const auto& d : draft.diagnostics) {
    by_pointer[d.pointer] = d.message;
    all += d.to_string() + "\n";
  }
  EXPECT_EQ(draft.diagnostics.size(), 6u) << all;
  EXPECT_EQ(by_pointer["/devices/robot2/on_fault"], R"(must be "hold" or "abort" (not "pause"))")
      << all;
  EXPECT_EQ(by_pointer["/net/transitions/load/timeout_s"], "expected a number, not a string")
      << all;
  EXPECT_EQ(by_pointer["/net/transitions/load/do/device"],
            R"(no device "robto2" (did you mean "robot2"?); the cell's devices: "robot2", "press")")
      << all;
  EXPECT_EQ(by_pointer["/net/transitions/press/out/dnoe"],
            R"(no place "dnoe" (did you mean "done"?))")
      << all;
  EXPECT_EQ(by_pointer["/net/transitions/press/timout_s"].rfind(
                R"(unknown member "timout_s" (did you mean "timeout_s"?))", 0),
            0u)
      << all;
  EXPECT_NE(by_pointer["/net/transitions/press/timout_s"].find(
                R"(allowed here: "description", "do", "fail", "in")"),
            std::string::npos)
      << all;
  EXPECT_EQ(by_pointer["/net/places/big/tokens"], "4294967296 is out of range (at most 4294967295)")
      << all;
  // What could be built is there for the device checks: both devices, the places.
  ASSERT_EQ(draft.cell.devices.size(), 2u);
  EXPECT_EQ(draft.cell.devices[0].name, "robot2");
  EXPECT_EQ(draft.cell.net.place_count(), 3u);
}

TEST(CellLoaderAllErrors, ADeviceWithAnUnresolvedParameterIsLeftOutNotReportedTwice) {
  const std::string text =
      R"({"cell": "t", "devices": {"d": {"type": "sim_device", "seed": "${nope}"}},
    "net": {"places": {"a": {"tokens": "${gone}"}}, "transitions": {"t": {"in": {"a": 1}}}}})";
  CellDraft draft = inspect_cell(text, "c.json");
  std::string all;
  for (const auto& d : draft.diagnostics) all += d.to_string() + "\n";
  ASSERT_EQ(draft.diagnostics.size(), 2u) << all;
  EXPECT_EQ(draft.diagnostics[0].pointer, "/devices/d/seed");
  EXPECT_EQ(draft.diagnostics[1].pointer, "/net/places/a/tokens");
  EXPECT_TRUE(draft.cell.devices.empty());
}

TEST(CellLoaderAllErrors, NotJsonStopsAtOnce) {
  CellDraft draft = inspect_cell("{\"cell\": ", "c.json");
  EXPECT_FALSE(draft.checkable);
  ASSERT_EQ(draft.diagnostics.size(), 1u);
}
