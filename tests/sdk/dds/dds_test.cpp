// cellvisor::dds: Reading's CDR bytes against fastcdr, and readings between participants over
// real DDS traffic, in one process and through cellvisor-dds in others.
#include <cellvisor/dds/participant.hpp>
#include <gtest/gtest.h>
#include <unistd.h>

#include <boost/asio/io_context.hpp>
#include <chrono>
#include <cstdio>
#include <fastcdr/Cdr.h>
#include <fastcdr/FastBuffer.h>
#include <nlohmann/json.hpp>
#include <thread>

using namespace cellvisor::dds;
using namespace std::chrono_literals;

namespace {

int test_domain() { return 100 + int((::getpid() + 7) % 120); }

std::vector<std::uint8_t> with_fastcdr(const Reading& r, eprosima::fastcdr::Cdr::Endianness e) {
  std::vector<char> buf(1024);
  eprosima::fastcdr::FastBuffer fb(buf.data(), buf.size());
  eprosima::fastcdr::Cdr cdr(fb, e, eprosima::fastcdr::Cdr::DDS_CDR);
  cdr.serialize_encapsulation();
  cdr << r.sensor << r.quantity << r.unit << r.value << r.stamp_ns << r.sequence;
  return {buf.begin(), buf.begin() + long(cdr.getSerializedDataLength())};
}

std::string run(const std::string& cmd) {
  std::string out;
  FILE* p = ::popen(cmd.c_str(), "r");
  char b[4096];
  while (std::size_t n = std::fread(b, 1, sizeof b, p)) out.append(b, n);
  ::pclose(p);
  return out;
}

}  // namespace

TEST(DdsReading, EncodesAsPlainLittleEndianCdr) {
  const Reading r{"s1", "q", "", 1.5, 2, 3};
  const std::vector<std::uint8_t> want = {
      0x00, 0x01, 0x00, 0x00,                          // encapsulation CDR_LE
      0x03, 0x00, 0x00, 0x00, 's',  '1',  0x00,        // sensor
      0x00,                                            // pad to 4
      0x02, 0x00, 0x00, 0x00, 'q',  0x00,              // quantity
      0x00, 0x00,                                      // pad to 4
      0x01, 0x00, 0x00, 0x00, 0x00,                    // unit ""
      0x00, 0x00, 0x00,                                // pad to 8
      0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xF8, 0x3F,  // 1.5
      0x02, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,  // stamp_ns
      0x03, 0x00, 0x00, 0x00};                         // sequence
  EXPECT_EQ(encode(r), want);
  EXPECT_EQ(with_fastcdr(r, eprosima::fastcdr::Cdr::LITTLE_ENDIANNESS), want);
}

TEST(DdsReading, AgreesWithFastcdrBothWays) {
  const std::vector<Reading> samples = {
      {"cam1", "presence", "", 1.0, 1797210566831969771, 1},
      {"laser.left", "distance", "mm", -0.125, -5, 4'000'000'000u},
      {std::string(255, 's'), std::string(63, 'q'), std::string(31, 'u'), 1e300, 0, 0},
      {"", "", "", 0, 0, 0}};
  for (const auto& r : samples) {
    const auto le = with_fastcdr(r, eprosima::fastcdr::Cdr::LITTLE_ENDIANNESS);
    EXPECT_EQ(encode(r), le) << r.sensor;
    EXPECT_EQ(encoded_size(r), le.size()) << r.sensor;
    EXPECT_LE(le.size(), reading_max_size());
    EXPECT_EQ(decode(le.data(), le.size()), r);
    const auto be = with_fastcdr(r, eprosima::fastcdr::Cdr::BIG_ENDIANNESS);
    ASSERT_EQ(be[1], 0x00) << "CDR_BE";
    EXPECT_EQ(decode(be.data(), be.size()), r) << "big-endian " << r.sensor;
  }
  EXPECT_EQ(encode(samples[2]).size(), reading_max_size());
}

TEST(DdsReading, RefusesWhatIsNotAReading) {
  EXPECT_THROW(encode({std::string(256, 's'), "", "", 0, 0, 0}), std::invalid_argument);
  EXPECT_THROW(encode({"s", std::string(64, 'q'), "", 0, 0, 0}), std::invalid_argument);
  EXPECT_THROW(encode({"s", "q", std::string("a\0b", 3), 0, 0, 0}), std::invalid_argument);
  const auto good = encode({"cam1", "presence", "", 1.0, 5, 6});
  for (std::size_t n = 0; n < good.size(); ++n) EXPECT_FALSE(decode(good.data(), n).has_value()) << "cut at " << n;
  auto bad = good;
  bad[1] = 0x02;  // PL_CDR_BE: not this type's encapsulation
  EXPECT_FALSE(decode(bad.data(), bad.size()));
  bad = good;
  bad[12] = 'x';  // the NUL ending "cam1"
  EXPECT_FALSE(decode(bad.data(), bad.size()));
  bad = good;
  bad[4] = 0xFF;  // a sensor name longer than its bound
  EXPECT_FALSE(decode(bad.data(), bad.size()));
}

TEST(DdsParticipant, ReadingsArriveInOrderOnTheExecutor) {
  boost::asio::io_context io;
  Participant a({test_domain(), "a"}), b({test_domain(), "b"});
  std::vector<Reading> got;
  std::thread::id on;
  // Keep-last history: a writer faster than its reader drops the oldest, so this one keeps all 200.
  const TopicQos qos{true, false, 256};
  auto reader = b.reader("cellvisor_test/order", io.get_executor(), [&](Reading r) {
    on = std::this_thread::get_id();
    got.push_back(std::move(r));
  }, qos);
  auto writer = a.writer("cellvisor_test/order", qos);
  ASSERT_TRUE(writer->wait_for_readers(1, 10s));
  for (std::uint32_t i = 1; i <= 200; ++i) ASSERT_TRUE(writer->write({"cam1", "count", "", double(i), 0, i}));
  EXPECT_TRUE(writer->wait_for_acknowledgments(10s));
  const auto deadline = std::chrono::steady_clock::now() + 10s;
  while (got.size() < 200 && std::chrono::steady_clock::now() < deadline) io.run_for(10ms);
  ASSERT_EQ(got.size(), 200u);
  for (std::uint32_t i = 0; i < 200; ++i) EXPECT_EQ(got[i].sequence, i + 1);
  EXPECT_EQ(on, std::this_thread::get_id()) << "handlers run on the executor's thread";
  EXPECT_EQ(reader->matched(), 1u);
  EXPECT_EQ(writer->matched(), 1u);
  // After the reader is gone, nothing more reaches the handler.
  reader.reset();
  EXPECT_TRUE(writer->write({"cam1", "count", "", 0, 0, 201}));
  io.run_for(200ms);
  EXPECT_EQ(got.size(), 200u);
  EXPECT_FALSE(writer->write({std::string(300, 'x'), "", "", 0, 0, 0})) << "over its bound: not serialized";
}

TEST(DdsParticipant, RefusesBadDomainsAndTopics) {
  EXPECT_THROW(Participant({233, "x"}), DdsError);
  Participant p({test_domain(), "x"});
  EXPECT_THROW(p.writer(""), DdsError);
  EXPECT_THROW(p.writer("two words"), DdsError);
  EXPECT_EQ(check_topic_name(std::string(256, 't')), "a topic name has at most 255 characters");
  EXPECT_EQ(check_topic_name("cell/sensors"), "");
}

TEST(CellvisorDds, PubAndEchoBetweenProcesses) {
  const std::string tool = std::string(CELLVISOR_BINARY_DIR) + "/bin/cellvisor-dds --domain " + std::to_string(test_domain());
  const std::string out = std::string(CELLVISOR_BINARY_DIR) + "/dds_test_echo.jsonl";
  std::remove(out.c_str());
  const std::string echo = tool + " echo cellvisor_test/tool --count 3 --seconds 30 > " + out + " &";
  ASSERT_EQ(std::system(echo.c_str()), 0);
  const std::string pub = run(tool + " pub cellvisor_test/tool --sensor gauge --quantity force --unit N --period-ms 10 "
                                     "--wait-ms 20000 1 -2.5 3e3 2>&1");
  EXPECT_EQ(pub, "cellvisor-dds: 3 reading(s) of gauge published on \"cellvisor_test/tool\" to 1 reader(s)\n");
  std::vector<nlohmann::json> lines;
  for (int i = 0; i < 100 && lines.size() < 3; ++i) {
    std::this_thread::sleep_for(50ms);
    lines.clear();
    const std::string text = run("cat " + out);
    std::size_t at = 0;
    for (std::size_t nl; (nl = text.find('\n', at)) != std::string::npos; at = nl + 1)
      lines.push_back(nlohmann::json::parse(text.substr(at, nl - at)));
  }
  ASSERT_EQ(lines.size(), 3u);
  const double values[] = {1, -2.5, 3000};
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(lines[i]["sensor"], "gauge");
    EXPECT_EQ(lines[i]["quantity"], "force");
    EXPECT_EQ(lines[i]["unit"], "N");
    EXPECT_EQ(lines[i]["value"], values[i]);
    EXPECT_EQ(lines[i]["sequence"], i + 1);
    EXPECT_GT(lines[i]["stamp_ns"].get<std::int64_t>(), 1'700'000'000'000'000'000);
  }
  // No reader: pub says so and publishes nothing.
  EXPECT_EQ(run(tool + " pub cellvisor_test/nobody --sensor g --wait-ms 300 1 2>&1; echo rc=$?"),
            "cellvisor-dds: 0 of 1 reader(s) on \"cellvisor_test/nobody\" in domain " + std::to_string(test_domain()) +
                " after 300 ms; nothing published\nrc=1\n");
}
