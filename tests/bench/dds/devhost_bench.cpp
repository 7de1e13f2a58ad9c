// What a device host costs per instruction: one instruction dispatched by the supervisor to a
// device and completed, in real time, with the device in cellvisord's process (on its own
// thread) against the same device in a process host (cellvisor-devhost, over Fast DDS shared
// memory), interleaved in one run. The device is the stall test plugin with "duration_s": 0,
// completing inside execute(), so the figures are the round trip's own. The anchor, in the same
// run: a raw Fast DDS ping-pong between this process and a child of it (the same message type,
// QoS and UDP transport as the links, no supervisor, no JSON, one sample echoed at a time).
// Prints the median and the 99th percentile of each, the difference of the medians, and the
// host's round trip against the raw one.
//   bench_devhost [INSTRUCTIONS] [ROUNDS]
#include <signal.h>
#include <spdlog/spdlog.h>
#include <sys/wait.h>
#include <unistd.h>

#include <HostMessage.h>
#include <HostMessagePubSubTypes.h>
#include <cellvisor/server/devhost/link.hpp>
#include <condition_variable>
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/DataReaderListener.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <mutex>

#include <algorithm>
#include <boost/asio/executor_work_guard.hpp>
#include <cellvisor/clocks.hpp>
#include <cellvisor/server/supervisor.hpp>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

using namespace cellvisor;
using namespace cellvisor::server;

namespace {

// One device, one transition that gives its token back: the supervisor dispatches for ever.
std::string cell(bool hosted) {
  return std::string(R"({
  "cell": "bench",
  "devices": {"dev": {"type": "stall", "duration_s": 0)") +
         (hosted ? R"(, "host": "process")" : "") + R"(}},
  "net": {
    "places": {"p": {"tokens": 1}},
    "transitions": {"t": {"in": {"p": 1}, "out": {"p": 1}, "do": {"device": "dev", "instruction": "work"}}}
  }
})";
}

// Wall-clock nanoseconds of each of `n` instructions (start to completion, one at a time).
std::vector<double> round_trips(const PluginRegistry& plugins, bool hosted, long n) {
  boost::asio::io_context io;
  RealClock clock;
  SupervisorOptions o;
  o.hosting.program = DEVHOST_PROGRAM;
  o.hosting.domain = 144;
  Supervisor sup(io, clock, plugins, parse_cell(cell(hosted), "bench.json"), o);
  if (auto d = sup.prepare(); !d.empty()) {
    std::fprintf(stderr, "bench_devhost: %s\n", d.front().to_string().c_str());
    std::exit(2);
  }
  std::vector<double> out;
  out.reserve(static_cast<std::size_t>(n));
  std::chrono::steady_clock::time_point started;
  sup.subscribe([&](const Event& e) {
    if (e.kind == "state" && e.data["state"] == "Idle")
      boost::asio::post(io, [&] { sup.command(packml::Command::Start); });
    if (e.kind == "step.start") started = std::chrono::steady_clock::now();
    if (e.kind == "step.complete") {
      out.push_back(
          std::chrono::duration<double, std::nano>(std::chrono::steady_clock::now() - started).count());
      if (static_cast<long>(out.size()) == n) io.stop();
    }
  });
  auto work = boost::asio::make_work_guard(io);
  sup.bring_up();
  io.run();
  return out;
}

// The raw anchor: one participant per end, a reliable writer and reader of HostMessage on two
// topics, over UDP (devhost::use_restart_safe_transports, as the links).
namespace fdds = eprosima::fastdds::dds;
using ReturnCode_t = eprosima::fastrtps::types::ReturnCode_t;
constexpr int kRawDomain = 146;

struct RawEnd : fdds::DataReaderListener {
  fdds::DomainParticipant* participant = nullptr;
  fdds::DataWriter* writer = nullptr;
  fdds::DataReader* reader = nullptr;
  fdds::TypeSupport type{new cellvisor::devhost::HostMessagePubSubType()};
  std::function<void(const cellvisor::devhost::HostMessage&)> on_sample;
  std::mutex mutex;
  std::condition_variable cv;
  bool matched = false;

  RawEnd(const char* out, const char* in) {
    auto* factory = fdds::DomainParticipantFactory::get_instance();
    fdds::DomainParticipantQos pq;
    factory->get_default_participant_qos(pq);
    server::devhost::use_restart_safe_transports(pq);
    participant = factory->create_participant(kRawDomain, pq);
    type.register_type(participant);
    auto* pub = participant->create_publisher(fdds::PUBLISHER_QOS_DEFAULT);
    auto* sub = participant->create_subscriber(fdds::SUBSCRIBER_QOS_DEFAULT);
    auto* to = participant->create_topic(out, type.get_type_name(), fdds::TOPIC_QOS_DEFAULT);
    auto* from = participant->create_topic(in, type.get_type_name(), fdds::TOPIC_QOS_DEFAULT);
    fdds::DataWriterQos wq = fdds::DATAWRITER_QOS_DEFAULT;
    wq.reliability().kind = fdds::RELIABLE_RELIABILITY_QOS;
    wq.history().depth = 1000;
    wq.reliable_writer_qos().times.heartbeatPeriod = eprosima::fastrtps::Duration_t(0, 50'000'000);
    fdds::DataReaderQos rq = fdds::DATAREADER_QOS_DEFAULT;
    rq.reliability().kind = fdds::RELIABLE_RELIABILITY_QOS;
    rq.history().depth = 1000;
    writer = pub->create_datawriter(to, wq);
    reader = sub->create_datareader(from, rq, this,
                                    fdds::StatusMask::data_available() << fdds::StatusMask::subscription_matched());
    if (!writer || !reader) {
      std::fprintf(stderr, "bench_devhost: Fast DDS refused the raw ping-pong's endpoints\n");
      std::exit(2);
    }
  }
  ~RawEnd() override {
    participant->delete_contained_entities();
    fdds::DomainParticipantFactory::get_instance()->delete_participant(participant);
  }
  void on_subscription_matched(fdds::DataReader*, const fdds::SubscriptionMatchedStatus& s) override {
    std::lock_guard lock(mutex);
    matched = s.current_count > 0;
    cv.notify_all();
  }
  void on_data_available(fdds::DataReader* r) override {
    cellvisor::devhost::HostMessage m;
    fdds::SampleInfo info;
    while (r->take_next_sample(&m, &info) == ReturnCode_t::RETCODE_OK)
      if (info.valid_data) on_sample(m);
  }
};

// The child: echoes every ping as a pong until killed.
[[noreturn]] void pong() {
  RawEnd end("bench_devhost/pong", "bench_devhost/ping");
  end.on_sample = [&](const cellvisor::devhost::HostMessage& m) {
    cellvisor::devhost::HostMessage reply = m;
    end.writer->write(&reply);
  };
  for (;;) ::pause();
}

// Round trips of `n` pings, one at a time, with a body the size of an execute request's.
std::vector<double> raw_round_trips(long n) {
  RawEnd end("bench_devhost/ping", "bench_devhost/pong");
  std::mutex m;
  std::condition_variable cv;
  std::uint64_t answered = 0;
  end.on_sample = [&](const cellvisor::devhost::HostMessage& msg) {
    std::lock_guard lock(m);
    answered = msg.seq();
    cv.notify_all();
  };
  {
    std::unique_lock lock(end.mutex);
    end.cv.wait(lock, [&] { return end.matched; });
  }
  std::vector<double> out;
  cellvisor::devhost::HostMessage ping;
  ping.kind("execute");
  ping.body(R"({"id":1,"name":"work","args":{}})");
  // The pong end's reader may match after this end's: the first pings wait for it.
  for (long i = -50; i < n; ++i) {
    ping.seq(static_cast<std::uint64_t>(i + 100));
    const auto t0 = std::chrono::steady_clock::now();
    end.writer->write(&ping);
    std::unique_lock lock(m);
    if (!cv.wait_for(lock, std::chrono::seconds(5), [&] { return answered == ping.seq(); })) {
      --i;  // lost before the pong end matched: sent again
      continue;
    }
    if (i >= 0)
      out.push_back(std::chrono::duration<double, std::nano>(std::chrono::steady_clock::now() - t0).count());
  }
  return out;
}

double quantile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<std::size_t>(q * static_cast<double>(v.size())))];
}

}  // namespace

int main(int argc, char** argv) {
  const long n = argc > 1 ? std::atol(argv[1]) : 2000;
  const int rounds = argc > 2 ? std::atoi(argv[2]) : 3;
  spdlog::set_level(spdlog::level::warn);
  PluginRegistry plugins;
  plugins.load(STALL_PLUGIN);
  const pid_t child = ::fork();
  if (child == 0) pong();
  std::vector<double> local, hosted, raw;
  for (int r = 0; r < rounds; ++r) {
    auto a = round_trips(plugins, false, n);
    auto b = round_trips(plugins, true, n);
    auto c = raw_round_trips(n);
    local.insert(local.end(), a.begin(), a.end());
    hosted.insert(hosted.end(), b.begin(), b.end());
    raw.insert(raw.end(), c.begin(), c.end());
  }
  ::kill(child, SIGKILL);
  ::waitpid(child, nullptr, 0);
  const double rm = quantile(raw, 0.5), r99 = quantile(raw, 0.99);
  const double lm = quantile(local, 0.5), l99 = quantile(local, 0.99);
  const double hm = quantile(hosted, 0.5), h99 = quantile(hosted, 0.99);
  std::printf("instruction round trip, %ld instructions x %d rounds, interleaved\n", n, rounds);
  std::printf("  in cellvisord (device thread): median %8.1f us   p99 %8.1f us\n", lm / 1e3, l99 / 1e3);
  std::printf("  in a process host (Fast DDS):  median %8.1f us   p99 %8.1f us\n", hm / 1e3, h99 / 1e3);
  std::printf("  raw Fast DDS ping-pong (anchor):  median %8.1f us   p99 %8.1f us\n", rm / 1e3, r99 / 1e3);
  std::printf("  cost of isolation per instruction (medians): %.1f us\n", (hm - lm) / 1e3);
  std::printf("  process host / raw ping-pong (medians): %.2fx\n", hm / rm);
  return 0;
}
