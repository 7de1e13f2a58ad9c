#include "wire.hpp"

#include <cellvisor/canopen/object_dictionary.hpp>
#include <gtest/gtest.h>

using namespace cellvisor::canopen;
using wire::bytes;
using wire::hex;

namespace {
struct ServerFixture : ::testing::Test {
  ObjectDictionary od;
  SdoServer server{od};
  ServerFixture() {
    od.add(0x1000, 0, "device type", DataType::u32, Access::ro, 0x00020192);
    od.add(0x6040, 0, "controlword", DataType::u16, Access::rw, 0);
    od.add(0x6041, 0, "statusword", DataType::u16, Access::ro, 0x0237);
    auto& v = od.add(0x6081, 0, "profile velocity", DataType::u32, Access::rw, 1000);
    v.max = 50000;
    od.add(0x2000, 1, "write only", DataType::u8, Access::wo, 0);
    od.add_string(0x1008, 0, "device name", Access::const_, "cellvisor drive");
    od.add_string(0x2001, 0, "label", Access::rw, "");
  }
  std::string ask(const std::string& req) {
    auto r = server.handle(bytes(req));
    return r ? hex(*r) : "none";
  }
};
}  // namespace

TEST_F(ServerFixture, ExpeditedUploadAndDownload) {
  EXPECT_EQ(ask("4041600000000000"), "4B41600037020000");
  EXPECT_EQ(ask("4000100000000000"), "4300100092010200");
  EXPECT_EQ(ask("2B40600006000000"), "6040600000000000");
  EXPECT_EQ(od.get(0x6040, 0), 6u);
}

TEST_F(ServerFixture, AbortCodesForBadRequests) {
  EXPECT_EQ(ask("4000300000000000"), "8000300000000206");  // no object
  EXPECT_EQ(ask("4000200200000000"), "8000200211000906");  // no sub-index
  EXPECT_EQ(ask("2B41600006000000"), "8041600002000106");  // read only
  EXPECT_EQ(ask("4000200100000000"), "8000200101000106");  // write only
  EXPECT_EQ(ask("2340600006000000"), "8040600010000706");  // 4 bytes into a u16
  EXPECT_EQ(ask("2381600060EA0000"), "8081600031000906");  // 60000 > max 50000
  EXPECT_EQ(od.get(0x6081, 0), 1000u);
  EXPECT_EQ(ask("E000000000000000"), "8000000001000405");  // unknown command specifier
  EXPECT_EQ(ask("0000000000000000"), "8000000001000405");  // segment without a transfer
}

TEST_F(ServerFixture, SegmentedUpload) {
  EXPECT_EQ(ask("4008100000000000"), "410810000F000000");
  EXPECT_EQ(ask("6000000000000000"), "0063656C6C766973");
  EXPECT_EQ(ask("7000000000000000"), "106F722064726976");
  EXPECT_EQ(ask("6000000000000000"), "0D65000000000000");
  EXPECT_FALSE(server.busy());
}

TEST_F(ServerFixture, SegmentedUploadToggleError) {
  EXPECT_EQ(ask("4008100000000000"), "410810000F000000");
  EXPECT_EQ(ask("7000000000000000"), "8008100000000305");
  EXPECT_FALSE(server.busy());
}

TEST_F(ServerFixture, SegmentedDownloadThroughClient) {
  const std::string text = "hello cellvisor, longer than one segment";
  auto t = SdoClientTransfer::download(0x2001, 0, std::vector<std::uint8_t>(text.begin(), text.end()));
  auto req = t.start();
  for (int guard = 0; guard < 20; ++guard) {
    auto resp = server.handle(req);
    ASSERT_TRUE(resp);
    auto a = t.on_response(*resp);
    if (a.step == SdoClientTransfer::Step::done) break;
    ASSERT_EQ(a.step, SdoClientTransfer::Step::send) << a.reason;
    req = a.frame;
  }
  const auto* e = od.find(0x2001, 0);
  EXPECT_EQ(std::string(e->value.begin(), e->value.end()), text);
  // And back up.
  auto u = SdoClientTransfer::upload(0x2001, 0);
  req = u.start();
  for (int guard = 0; guard < 20; ++guard) {
    auto resp = server.handle(req);
    ASSERT_TRUE(resp);
    auto a = u.on_response(*resp);
    if (a.step == SdoClientTransfer::Step::done) break;
    ASSERT_EQ(a.step, SdoClientTransfer::Step::send) << a.reason;
    req = a.frame;
  }
  EXPECT_EQ(std::string(u.data().begin(), u.data().end()), text);
}

TEST_F(ServerFixture, SegmentedDownloadToReadOnlyAbortsAtInitiate) {
  EXPECT_EQ(ask("2108100005000000"), "8008100002000106");
}

TEST_F(ServerFixture, ClientAbortEndsTransferSilently) {
  EXPECT_EQ(ask("4008100000000000"), "410810000F000000");
  EXPECT_EQ(ask("8008100000000405"), "none");
  EXPECT_FALSE(server.busy());
}

TEST_F(ServerFixture, ValidateHookAnswersWithItsCode) {
  od.find(0x6040, 0)->validate = [](std::span<const std::uint8_t> d) -> std::uint32_t {
    return d[0] == 0xFF ? abort_code::invalid_value : 0;
  };
  EXPECT_EQ(ask("2B406000FF000000"), "8040600030000906");
  EXPECT_EQ(ask("2B40600007000000"), "6040600000000000");
}
