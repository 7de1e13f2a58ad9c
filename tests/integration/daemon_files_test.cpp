// The files a cell names, against the real cellvisord: a cell.reload of a net that is /dev/zero,
// a FIFO, a huge file, a symlink out of the cell's folder or an unrelated file is refused with
// words while the daemon goes on answering; a long reload leaves other clients answered and
// SIGTERM still stops the daemon.
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <cellvisor/server/api/errors.hpp>
#include <map>

#include "api_harness.hpp"

using namespace apitest;
namespace code = cellvisor::server::api::code;
using ojson = nlohmann::ordered_json;

namespace {

const char* kUnrelated = "root:$6$s3cr3t$hash:19000:0:99999:7:::\n";

// A folder holding an editable copy of the API test cell, and a folder beside it.
class Scratch {
 public:
  Scratch() {
    static int counter = 0;
    root_ = fs::temp_directory_path() /
            ("cellvisor-files-" + std::to_string(::getpid()) + "-" + std::to_string(++counter));
    fs::create_directories(root_ / "cell");
    fs::create_directories(root_ / "elsewhere");
    fs::copy_file(test_cell(), file());
  }
  ~Scratch() {
    std::error_code ec;
    fs::remove_all(root_, ec);
  }
  fs::path dir() const { return root_ / "cell"; }
  fs::path outside() const { return root_ / "elsewhere"; }
  fs::path file() const { return dir() / "cell.json"; }
  ojson read() const { return ojson::parse(slurp(file())); }
  void write(const ojson& j) const { std::ofstream(file()) << j.dump(2) << "\n"; }

 private:
  fs::path root_;
};

std::string messages(const json& reply) {
  std::string s;
  for (const auto& d : reply["error"]["data"]["diagnostics"])
    s += d["message"].get<std::string>() + "\n";
  return s;
}

}  // namespace

TEST(DaemonFiles, AReloadOfANetThatIsNoRegularFileIsRefusedWithWordsAndTheDaemonAnswersOn) {
  Scratch s;
  Daemon d({"--virtual-time"}, true, true, s.file());
  auto admin = d.client(kAdminToken);
  auto observer = d.client(kObserverToken);
  const ojson good = s.read();

  ASSERT_EQ(::mkfifo((s.dir() / "net.fifo").c_str(), 0600), 0);
  { std::ofstream(s.dir() / "huge.pnml"); }
  fs::resize_file(s.dir() / "huge.pnml", std::uintmax_t{1} << 30);  // sparse: no disk used
  std::ofstream(s.outside() / "other.pnml") << "<pnml/>\n";
  fs::create_symlink(s.outside() / "other.pnml", s.dir() / "linked.pnml");
  std::ofstream(s.dir() / "shadow") << kUnrelated;

  const std::vector<std::pair<std::string, std::string>> cases = {
      {"/dev/zero", "/dev/zero: is a character device, not a regular file"},
      {"net.fifo", "net.fifo: is a FIFO, not a regular file"},
      {"huge.pnml", "huge.pnml: is larger than the limit of 16777216 bytes"},
      {"linked.pnml", "linked.pnml: leads through a symlink to " +
                          (s.outside() / "other.pnml").string() + ", outside the cell's folder"},
      {"shadow", "shadow: pnml: "},
  };
  for (const auto& [pnml, words] : cases) {
    ojson bad = good;
    bad["net"] = {{"pnml", pnml}};
    s.write(bad);
    const json reply = admin.request("cell.reload");
    ASSERT_TRUE(reply.contains("error")) << pnml << ": " << reply.dump();
    EXPECT_EQ(reply["error"]["code"], code::kInvalidCell) << pnml << ": " << reply.dump();
    const std::string m = messages(reply);
    EXPECT_NE(m.find(words), std::string::npos) << pnml << ": " << m;
    EXPECT_EQ(m.find("s3cr3t"), std::string::npos) << m;
    EXPECT_EQ(m.find("root"), std::string::npos) << m;
    // Answered after each refusal, the cell in use unchanged.
    EXPECT_EQ(observer.call("cell.state")["state"], "Idle") << pnml;
  }
  // And the cell file itself replaced by a FIFO: refused too, nothing waits for a writer.
  fs::remove(s.file());
  ASSERT_EQ(::mkfifo(s.file().c_str(), 0600), 0);
  const json reply = admin.request("cell.reload");
  EXPECT_NE(messages(reply).find("cannot read the cell file: is a FIFO, not a regular file"),
            std::string::npos)
      << reply.dump();
  EXPECT_EQ(admin.call("cell.describe")["generation"], 1);
  EXPECT_TRUE(d.running());
}

// A cell file of 15 MB (under the limit) takes a while to read and check: other connections
// are answered meanwhile, and SIGTERM stops the daemon during the reload.
TEST(DaemonFiles, ALongReloadLeavesOtherClientsAnsweredAndSigtermStillStops) {
  Scratch s;
  Daemon d({"--virtual-time"}, true, true, s.file());
  ojson big = s.read();
  big["description"] = std::string(15'000'000, 'x');
  s.write(big);

  RawConnection admin(d.port());
  admin.send(rpc(1, "session.login", {{"token", kAdminToken}}).dump() + "\n");
  ASSERT_TRUE(admin.message().contains("result"));
  auto observer = d.client(kObserverToken);

  admin.send(rpc(2, "cell.reload").dump() + "\n");
  // The supervisor's thread is free while the worker reads: the observer is answered before
  // the reload finishes.
  EXPECT_EQ(observer.call("cell.state")["state"], "Idle");
  const auto early = admin.line(std::chrono::milliseconds(0));
  EXPECT_FALSE(early.has_value()) << "the reload was answered before another client: "
                                  << early.value_or("");
  const json reply = early ? json::parse(*early) : admin.message(std::chrono::milliseconds(60000));
  EXPECT_EQ(reply["result"]["generation"], 2) << reply.dump().substr(0, 400);

  // Once more, and SIGTERM while it is being read.
  admin.send(rpc(3, "cell.reload").dump() + "\n");
  EXPECT_EQ(observer.call("cell.state")["state"], "Idle");
  ASSERT_EQ(::kill(d.pid(), SIGTERM), 0);
  EXPECT_EQ(d.wait_exit(std::chrono::seconds(20)), 0) << d.stderr_text().substr(0, 2000);
}

// A reload answers with every independent problem too: the file's and its devices' settings.
TEST(DaemonFiles, AReloadReportsTheFilesAndTheDevicesProblemsInOneAnswer) {
  Scratch s;
  Daemon d({"--virtual-time"}, true, true, s.file());
  auto admin = d.client(kAdminToken);
  ojson bad = s.read();
  bad["devices"]["press"]["on_fault"] = "pause";
  bad["devices"]["robot"]["seed"] = -1;
  bad["net"]["transitions"]["unload"]["do"]["device"] = "robto";
  s.write(bad);
  const json reply = admin.request("cell.reload");
  ASSERT_EQ(reply["error"]["code"], code::kInvalidCell) << reply.dump();
  std::map<std::string, std::string> by_pointer;
  for (const auto& x : reply["error"]["data"]["diagnostics"])
    by_pointer[x["pointer"]] = x["message"];
  EXPECT_EQ(by_pointer.size(), 3u) << reply.dump();
  EXPECT_EQ(by_pointer["/devices/press/on_fault"], R"(must be "hold" or "abort" (not "pause"))");
  EXPECT_EQ(by_pointer["/devices/robot/seed"], "-1 is below the minimum 0");
  EXPECT_NE(by_pointer["/net/transitions/unload/do/device"].find(R"(did you mean "robot"?)"),
            std::string::npos);
  EXPECT_EQ(admin.call("cell.describe")["generation"], 1);
}
