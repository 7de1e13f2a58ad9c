// The real cellvisord with the real CANopen plugins on the kernel's own SocketCAN, inside the VM
// (run-in-vm.sh copies cellvisord, the plugins, cellvisor-drive-sim and the cell next to this
// program): a 2-joint modular robot on vcan0 and a linear stage on vcan1, their three drives
// cellvisor-drive-sim processes, run in real time to Complete. The drives' own candump logs show
// what reached them. Time in the emulated guest is real but slow and uneven (slower still in a
// sanitizer build): the cell's heartbeat and SDO timeouts are 5 s, its SYNC 50 Hz, and nothing here
// asserts how fast anything ran.
#include <gtest/gtest.h>
#include <linux/can.h>
#include <net/if.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "../sdk/canopen/process.hpp"
#include "support/run.hpp"

using nlohmann::json;
using namespace std::chrono_literals;

using cellvisor::test::frames_with_id;

namespace {

bool have_socketcan() {
  const int s = ::socket(PF_CAN, SOCK_RAW, CAN_RAW);
  if (s < 0) return false;
  ::close(s);
  return ::if_nametoindex("vcan0") != 0 && ::if_nametoindex("vcan1") != 0;
}

std::string beside_me(const std::string& name) {
  return (std::filesystem::read_symlink("/proc/self/exe").parent_path() / name).string();
}

bool has(const std::vector<std::string>& v, const std::string& x) {
  return std::find(v.begin(), v.end(), x) != v.end();
}

}  // namespace

TEST(CellvisordVm, TheRobotAndTheStageRunToCompleteOnSocketcanAgainstDriveProcesses) {
  if (!have_socketcan()) {
    if (std::getenv("CELLVISOR_IN_VM") != nullptr) FAIL() << "no SocketCAN inside the VM";
    GTEST_SKIP() << "this kernel has no SocketCAN; the test runs through tests/vm/run-in-vm.sh";
  }
  const std::string daemon = beside_me("cellvisord"), sim = beside_me("cellvisor-drive-sim"),
                    cell = beside_me("cell/vm-cell.json");
  for (const auto& f : {daemon, sim, cell})
    ASSERT_TRUE(std::filesystem::exists(f)) << f << " was not copied next to the test";

  // The robot's two joints on vcan0 (one process each), the stage's drive on vcan1.
  const std::string tmp = ::testing::TempDir();
  const std::vector<std::string> logs = {tmp + "/vm_joint1.log", tmp + "/vm_joint2.log",
                                         tmp + "/vm_stage.log"};
  std::vector<std::unique_ptr<cotest::Process>> drives;
  for (int j = 1; j <= 2; ++j)
    drives.push_back(std::make_unique<cotest::Process>(
        std::vector<std::string>{sim, "--bus", "socketcan:vcan0", "--node", std::to_string(j),
                                 "--can-log", logs[std::size_t(j - 1)]}));
  drives.push_back(std::make_unique<cotest::Process>(std::vector<std::string>{
      sim, "--bus", "socketcan:vcan1", "--node", "1", "--can-log", logs[2]}));
  for (auto& d : drives) ASSERT_TRUE(d->read_line(30s)) << "a drive simulator did not boot";

  const std::string summary = tmp + "/vm_summary.json", events = tmp + "/vm_events.jsonl";
  const auto r = cellvisor::test::run(
      daemon + " " + cell + " --plugin-path " + beside_me("plugins") +
          " --listen 127.0.0.1:0 --autostart --exit-when-complete --log-level info"
          " --summary-json " +
          summary + " --event-log " + events,
      tmp + "/vm_cellvisord");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json sum = json::parse(cellvisor::test::read_file(summary));
  EXPECT_EQ(sum["state"], "Complete");
  EXPECT_EQ(sum["steps_completed"], 4);
  EXPECT_EQ(sum["steps_failed"], 0);
  for (const auto& e : cellvisor::test::read_json_lines(events))
    EXPECT_NE(e["kind"], "device.fault") << e.dump();
  EXPECT_NE(r.err.find("[robot] drive robot.j1 (node 1): feedback TPDO1 statusword 0x6041"),
            std::string::npos)
      << r.err;
  EXPECT_NE(r.err.find("[stage] drive stage (node 1): feedback TPDO1"), std::string::npos) << r.err;

  drives.clear();  // the logs are complete once the drives are gone
  // Each joint: configured and started by NMT, a stream of CSP set-points (RPDO1) reaching the
  // goal of R_reach (q 0.5 and 0.4 rad at 10,000 increments/rad) and back to 0, and its
  // statusword through the power states to operation enabled in CSP (0x1237).
  const char* goal[] = {"88130000", "A00F0000"};  // 5000, 4000
  for (int j = 1; j <= 2; ++j) {
    const auto& log = logs[std::size_t(j - 1)];
    char start[8];
    std::snprintf(start, sizeof start, "01%02X", unsigned(j));
    EXPECT_TRUE(has(frames_with_id(log, 0x000), start)) << "joint " << j;
    const auto setpoints = frames_with_id(log, 0x200 + unsigned(j));
    EXPECT_GT(setpoints.size(), 20u) << "joint " << j;
    EXPECT_TRUE(has(setpoints, goal[j - 1])) << "joint " << j;
    EXPECT_TRUE(has(setpoints, "00000000")) << "joint " << j;
    const auto status = frames_with_id(log, 0x180 + unsigned(j));
    EXPECT_TRUE(has(status, "3712")) << "joint " << j;
    EXPECT_GE(std::set<std::string>(status.begin(), status.end()).size(), 3u) << "joint " << j;
  }
  // The stage: its two targets by SDO (0x607A = 30000 increments for station B, then 0 for A),
  // each written once.
  const auto sdo = frames_with_id(logs[2], 0x601);
  EXPECT_EQ(std::count(sdo.begin(), sdo.end(), "237A600030750000"), 1);
  EXPECT_EQ(std::count(sdo.begin(), sdo.end(), "237A600000000000"), 1);
}
