// cellctl against the real daemon: output, exit codes, tokens from the environment.
#include <gtest/gtest.h>

#include <array>
#include <cstdio>

#include "api_harness.hpp"

using namespace apitest;

namespace {

struct CtlRun {
  int code;
  std::string out;
};

CtlRun cellctl(const Daemon& d, const std::string& args, const std::string& env = {}) {
  const std::string cmd = env + " " + bin("cellctl").string() + " --host 127.0.0.1:" + std::to_string(d.port()) + " " +
                          args + " 2>&1";
  FILE* p = ::popen(cmd.c_str(), "r");
  std::string out;
  std::array<char, 4096> buf{};
  while (std::size_t n = std::fread(buf.data(), 1, buf.size(), p)) out.append(buf.data(), n);
  const int status = ::pclose(p);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, out};
}

}  // namespace

TEST(ApiCellctl, StateCommandsAndExitCodes) {
  Daemon d({"--virtual-time"});
  CtlRun r = cellctl(d, "state");
  EXPECT_EQ(r.code, 2) << r.out;  // no token
  EXPECT_NE(r.out.find("needs a token"), std::string::npos) << r.out;
  r = cellctl(d, "--token " + kObserverToken + " state");
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("Idle (Production mode)"), std::string::npos) << r.out;
  r = cellctl(d, "--json state", "CELLVISOR_TOKEN=" + kObserverToken);
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_EQ(json::parse(r.out)["state"], "Idle");
  r = cellctl(d, "start", "CELLVISOR_TOKEN=" + kObserverToken);
  EXPECT_EQ(r.code, 2) << r.out;  // observer may not
  r = cellctl(d, "unhold", "CELLVISOR_TOKEN=" + kOperatorToken);
  EXPECT_EQ(r.code, 1) << r.out;  // not valid in Idle
  r = cellctl(d, "devices", "CELLVISOR_TOKEN=" + kOperatorToken);
  EXPECT_EQ(r.code, 0);
  EXPECT_NE(r.out.find("robot  sim_device  active"), std::string::npos) << r.out;
  r = cellctl(d, "exec robot pick '{\"at\":\"raw\"}'", "CELLVISOR_TOKEN=" + kOperatorToken);
  EXPECT_EQ(r.code, 1) << r.out;  // production mode
  EXPECT_NE(r.out.find("Manual mode"), std::string::npos) << r.out;
  EXPECT_EQ(cellctl(d, "mode manual", "CELLVISOR_TOKEN=" + kOperatorToken).code, 0);
  r = cellctl(d, "exec robot pick '{\"at\":\"raw\"}'", "CELLVISOR_TOKEN=" + kOperatorToken);
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_EQ(cellctl(d, "mode production", "CELLVISOR_TOKEN=" + kOperatorToken).code, 0);
  r = cellctl(d, "marking", "CELLVISOR_TOKEN=" + kOperatorToken);
  EXPECT_NE(r.out.find("raw 3"), std::string::npos) << r.out;
  EXPECT_EQ(cellctl(d, "start", "CELLVISOR_TOKEN=" + kOperatorToken).code, 0);
  r = cellctl(d, "watch --until Complete", "CELLVISOR_TOKEN=" + kOperatorToken);
  EXPECT_EQ(r.code, 0) << r.out;
  r = cellctl(d, "estop 'test stop'", "CELLVISOR_TOKEN=" + kObserverToken);
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("Abort"), std::string::npos) << r.out;
}

TEST(ApiCellctl, WatchPrintsOneLinePerEventUntilComplete) {
  Daemon d({"--virtual-time"});
  const std::string out = (d.dir() / "watch.txt").string();
  const std::string cmd = "CELLVISOR_TOKEN=" + kObserverToken + " " + bin("cellctl").string() + " --host 127.0.0.1:" +
                          std::to_string(d.port()) + " watch --kinds state,step --until Complete >" + out +
                          " 2>&1 & echo $!";
  FILE* p = ::popen(cmd.c_str(), "r");
  char pidbuf[32] = {};
  ASSERT_TRUE(std::fgets(pidbuf, sizeof pidbuf, p));
  ::pclose(p);
  for (int i = 0; i < 500 && slurp(out).find("watching") == std::string::npos; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  ASSERT_NE(slurp(out).find("watching"), std::string::npos) << slurp(out);
  CtlRun r = cellctl(d, "start", "CELLVISOR_TOKEN=" + kOperatorToken);
  ASSERT_EQ(r.code, 0) << r.out;
  for (int i = 0; i < 500 && slurp(out).find("state    Complete") == std::string::npos; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  const std::string text = slurp(out);
  EXPECT_NE(text.find("state    Execute"), std::string::npos) << text;
  EXPECT_NE(text.find("start    load              robot.pick          workpiece 1"), std::string::npos) << text;
  EXPECT_NE(text.find("done     unload            robot.place         workpiece 3"), std::string::npos) << text;
  EXPECT_NE(text.find("state    Complete"), std::string::npos) << text;
}

TEST(ApiCellctl, HashTokenPrintsATokensFileLine) {
  const std::string cmd = "echo -n 'abc' | " + bin("cellctl").string() + " hash-token --role admin";
  FILE* p = ::popen(cmd.c_str(), "r");
  char buf[256] = {};
  ASSERT_TRUE(std::fgets(buf, sizeof buf, p));
  ::pclose(p);
  EXPECT_STREQ(buf, "admin ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad\n");
}

TEST(ApiCellctl, NoServerIsExitThree) {
  Daemon d({"--virtual-time"});
  const int port = d.port();
  ::kill(d.pid(), SIGTERM);
  d.wait_exit(std::chrono::seconds(10));
  const std::string cmd = bin("cellctl").string() + " --host 127.0.0.1:" + std::to_string(port) + " state 2>/dev/null";
  const int status = std::system(cmd.c_str());
  EXPECT_EQ(WEXITSTATUS(status), 3);
}
