// cellvisor-devhost as a real process running sim_device, driven over DDS by a Link from this
// test (the proxy's end of the wire, without the supervisor): the requests and answers of the
// protocol, instruction ids that never run twice (within a run of the host and across a SIGKILL
// and a restart, from its log), and a vanished host seen within its lease.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cellvisor/server/devhost/link.hpp>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <support/devhost.hpp>

namespace {

namespace fs = std::filesystem;
using cellvisor::server::devhost::End;
using cellvisor::server::devhost::Json;
using cellvisor::server::devhost::Link;
using cellvisor::server::devhost::LinkOptions;
using cellvisor::server::devhost::Message;
using cellvisor::test::DevHostProcess;

constexpr int kDomain = 141;  // this test's own DDS domain

// The proxy's end, with what arrives queued for the test to wait on.
class Client {
 public:
  explicit Client(const std::string& host)
      : link_(End::proxy, LinkOptions{kDomain, host, std::chrono::milliseconds(500), ""},
              [this](Message m) {
                std::lock_guard lock(mutex_);
                inbox_.push_back(std::move(m));
                cv_.notify_all();
              },
              [this](bool alive) {
                std::lock_guard lock(mutex_);
                if (!alive) ++lost_;
                cv_.notify_all();
              }) {}

  Link& link() { return link_; }
  // The next message that `match` accepts (others stay queued); throws after `limit`.
  template <class Pred>
  Message wait(Pred match, std::chrono::milliseconds limit = std::chrono::seconds(10)) {
    std::unique_lock lock(mutex_);
    Message out;
    const bool got = cv_.wait_for(lock, limit, [&] {
      for (auto it = inbox_.begin(); it != inbox_.end(); ++it)
        if (match(*it)) {
          out = std::move(*it);
          inbox_.erase(it);
          return true;
        }
      return false;
    });
    if (!got) throw std::runtime_error("no such message in time");
    return out;
  }
  Message reply(std::uint64_t seq) {
    return wait([seq](const Message& m) { return m.kind == "reply" && m.seq == seq; });
  }
  Message done(std::uint64_t id) {
    return wait([id](const Message& m) { return m.kind == "done" && m.body.value("id", 0ull) == id; });
  }
  // Asks until answered: the host's reader may match a little after ours did.
  Message attach() {
    for (int i = 0;; ++i) {
      const std::uint64_t seq = next_seq_++;
      link_.send("attach", seq, Json::object());
      try {
        return wait([seq](const Message& m) { return m.kind == "reply" && m.seq == seq; },
                    std::chrono::milliseconds(200));
      } catch (const std::exception&) {
        if (i > 50) throw;
      }
    }
  }
  Message call(const std::string& kind, const Json& body) {
    const std::uint64_t seq = next_seq_++;
    EXPECT_TRUE(link_.send(kind, seq, body));
    return reply(seq);
  }
  int lost() {
    std::lock_guard lock(mutex_);
    return lost_;
  }
  bool wait_lost(int n, std::chrono::milliseconds limit) {
    std::unique_lock lock(mutex_);
    return cv_.wait_for(lock, limit, [&] { return lost_ >= n; });
  }
  std::size_t count(const std::string& kind, std::uint64_t id) {
    std::lock_guard lock(mutex_);
    std::size_t n = 0;
    for (const auto& m : inbox_) n += m.kind == kind && m.body.value("id", 0ull) == id;
    return n;
  }

 private:
  std::mutex mutex_;
  std::condition_variable cv_;
  std::deque<Message> inbox_;
  int lost_ = 0;
  std::uint64_t next_seq_ = 1;
  Link link_;
};

Json press_config() {
  return {{"type", "sim_device"},
          {"seed", 3},
          {"instructions",
           {{"form", {{"duration_s", 0.3}}}, {"hold", {{"duration_s", 5.0}}}, {"tap", {{"duration_s", 0.0}}}}}};
}

Json instruction(std::uint64_t id, const std::string& name) {
  return {{"instruction", {{"id", id}, {"name", name}, {"args", Json::object()}}}};
}

class DevhostLinkTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("devhost-link-" + std::to_string(::getpid()));
    fs::create_directories(dir_);
    name_ = "press-" + std::to_string(::getpid());
  }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(dir_, ec);
    cellvisor::test::clean_dds_shm();
  }
  std::unique_ptr<DevHostProcess> host() {
    return std::make_unique<DevHostProcess>(
        fs::path(CELLVISOR_BINARY_DIR) / "bin/cellvisor-devhost",
        std::vector<std::string>{"--name", name_, "--domain", std::to_string(kDomain), "--plugin",
                                 std::string(CELLVISOR_PLUGIN_DIR) + "/cellvisor_sim_device.so",
                                 "--log", (dir_ / "press.log").string(), "--lease", "0.5"},
        dir_ / "host.err");
  }
  void configure(Client& c) {
    Message r = c.call("configure", {{"device", "press"},
                                     {"type", "sim_device"},
                                     {"config", press_config()},
                                     {"cell_dir", dir_.string()},
                                     {"frames", Json::object()}});
    ASSERT_TRUE(r.body.contains("description")) << r.body.dump();
    ASSERT_EQ(r.body["description"]["type"], "sim_device");
    ASSERT_FALSE(c.call("activate", Json::object()).body.contains("error"));
  }
  fs::path dir_;
  std::string name_;
};

TEST_F(DevhostLinkTest, DescribesConfiguresAndRefusesWithWords) {
  auto h = host();
  Client c(name_);
  ASSERT_TRUE(c.link().wait_for_peer(std::chrono::seconds(10))) << h->text();
  Message a = c.attach();
  EXPECT_EQ(a.body["configured"], false);
  EXPECT_NE(a.sender, 0u);
  // Before configure: refused with why.
  Message early = c.call("status", Json::object());
  EXPECT_NE(early.body.value("error", "").find("no device configured"), std::string::npos)
      << early.body.dump();
  // An unknown type and a setting the schema refuses, each located.
  Message bad_type = c.call("configure", {{"device", "press"}, {"type", "nope"}, {"config", Json::object()}});
  EXPECT_EQ(bad_type.body.value("pointer", ""), "/type");
  EXPECT_NE(bad_type.body.value("error", "").find("sim_device"), std::string::npos);
  Json wrong = press_config();
  wrong["instructions"]["form"]["duration_s"] = "long";
  Message bad = c.call("configure", {{"device", "press"}, {"type", "sim_device"}, {"config", wrong}});
  EXPECT_EQ(bad.body.value("pointer", "").rfind("/instructions/form/duration_s", 0), 0u)
      << bad.body.dump();
  configure(c);
  Message d = c.call("describe", Json::object());
  std::vector<std::string> names;
  for (const auto& i : d.body["description"]["instructions"]) names.push_back(i["name"]);
  EXPECT_EQ(names, (std::vector<std::string>{"form", "hold", "tap"}));
  Message s = c.call("status", Json::object());
  EXPECT_TRUE(s.body["status"].is_object()) << s.body.dump();
  // Another device on the same host is refused; the same configuration again is not.
  Json other = press_config();
  other["seed"] = 4;
  EXPECT_TRUE(c.call("configure", {{"device", "press"}, {"type", "sim_device"}, {"config", other}})
                  .body.contains("error"));
  EXPECT_TRUE(c.call("configure", {{"device", "press"}, {"type", "sim_device"}, {"config", press_config()}})
                  .body.contains("description"));
}

TEST_F(DevhostLinkTest, AnInstructionIdNeverRunsTwice) {
  auto h = host();
  {
    Client c(name_);
    ASSERT_TRUE(c.link().wait_for_peer(std::chrono::seconds(10))) << h->text();
    c.attach();
    configure(c);
    // Sent twice while it runs, once more after it ended: one run, the same answer.
    ASSERT_TRUE(c.link().send("execute", 0, instruction(5, "form")));
    ASSERT_TRUE(c.link().send("execute", 0, instruction(5, "form")));
    Message first = c.done(5);
    EXPECT_EQ(first.body["outcome"]["ok"], true) << first.body.dump();
    ASSERT_TRUE(c.link().send("execute", 0, instruction(5, "form")));
    Message again = c.done(5);
    EXPECT_EQ(again.body["outcome"], first.body["outcome"]);
    // Only those two completions: the duplicate sent while it ran got none of its own.
    c.call("status", Json::object());
    EXPECT_EQ(c.count("done", 5), 0u);

    // Killed in the middle of instruction 6.
    ASSERT_TRUE(c.link().send("execute", 0, instruction(6, "hold")));
    c.wait([](const Message& m) { return m.kind == "accepted" && m.body.value("id", 0ull) == 6; });
    h->kill();
    // Seen as gone within the lease (0.5 s) and its announcement; the bound asserted here is
    // only a generous ceiling for a loaded machine, not a timing figure.
    EXPECT_TRUE(c.wait_lost(1, std::chrono::seconds(30)));
  }
  cellvisor::test::clean_dds_shm();
  // The restarted host reads its log: 5 finished, 6 was running when the last run ended.
  h->start();
  Client c(name_);
  ASSERT_TRUE(c.link().wait_for_peer(std::chrono::seconds(10))) << h->text();
  EXPECT_EQ(c.attach().body["configured"], false);
  configure(c);
  ASSERT_TRUE(c.link().send("execute", 0, instruction(6, "hold")));
  Message six = c.done(6);
  EXPECT_EQ(six.body["outcome"]["ok"], false);
  EXPECT_EQ(six.body["outcome"]["code"], "interrupted") << six.body.dump();
  ASSERT_TRUE(c.link().send("execute", 0, instruction(5, "form")));
  EXPECT_EQ(c.done(5).body["outcome"]["ok"], true);
  // query_outcome answers from the same record.
  Message q = c.call("query_outcome", instruction(5, "form"));
  EXPECT_EQ(q.body["outcome"]["kind"], "done") << q.body.dump();
  // A new id runs.
  ASSERT_TRUE(c.link().send("execute", 0, instruction(7, "tap")));
  EXPECT_EQ(c.done(7).body["outcome"]["ok"], true);

  const auto log = cellvisor::test::read_host_log(dir_ / "press.log");
  EXPECT_EQ(log.starts.at(5), 1);
  EXPECT_EQ(log.starts.at(6), 1);
  EXPECT_EQ(log.starts.at(7), 1);
  EXPECT_EQ(log.ends.at(6)["code"], "interrupted");
}

TEST_F(DevhostLinkTest, AHostThatLosesItsSupervisorStopsItsDevice) {
  auto h = host();
  {
    Client c(name_);
    ASSERT_TRUE(c.link().wait_for_peer(std::chrono::seconds(10))) << h->text();
    c.attach();
    configure(c);
    Json slow = instruction(9, "hold");
    ASSERT_TRUE(c.link().send("execute", 0, slow));
    c.wait([](const Message& m) { return m.kind == "accepted"; });
  }  // the proxy's participant goes away
  // Its own record says how instruction 9 ended: stopped by the host, not finished.
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  cellvisor::test::HostLog log;
  while (std::chrono::steady_clock::now() < until) {
    log = cellvisor::test::read_host_log(dir_ / "press.log");
    if (log.ends.count(9)) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_TRUE(log.ends.count(9)) << h->text();
  EXPECT_EQ(log.ends[9]["code"], "emergency_stop") << log.ends[9].dump();
  EXPECT_NE(h->text().find("the supervisor is gone"), std::string::npos);
}

}  // namespace
