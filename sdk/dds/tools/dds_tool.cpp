// cellvisor-dds: publish and watch cellvisor's sensor readings on DDS, for integrators bringing
// up a sensor and for tests that put a sensor in another process.
//
//   cellvisor-dds [--domain D] pub TOPIC --sensor S [--quantity Q] [--unit U] [--period-ms P]
//                 [--readers N] [--wait-ms W] VALUE...
//   cellvisor-dds [--domain D] echo TOPIC [--count N] [--seconds S]
#include <cellvisor/dds/participant.hpp>

#include <CLI/CLI.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/signal_set.hpp>
#include <boost/asio/steady_timer.hpp>
#include <nlohmann/json.hpp>

#include <chrono>
#include <cstdio>
#include <iostream>
#include <thread>

using namespace cellvisor::dds;

namespace {

std::int64_t now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"cellvisor-dds: publish and watch sensor readings (cellvisor::dds::Reading) on DDS"};
  app.require_subcommand(1);
  int domain = 0;
  bool best_effort = false, transient_local = false;
  app.add_option("--domain", domain, "DDS domain id")->capture_default_str()->check(CLI::Range(0, 232));
  app.add_flag("--best-effort", best_effort, "best-effort instead of reliable QoS");
  app.add_flag("--transient-local", transient_local, "transient-local durability (late readers get the last samples)");

  auto* pub = app.add_subcommand("pub", "publish VALUE... as readings of one sensor");
  std::string topic, sensor, quantity = "value", unit;
  std::vector<double> values;
  int period_ms = 100, readers = 1, wait_ms = 5000;
  pub->add_option("TOPIC", topic, "the topic")->required();
  pub->add_option("VALUE", values, "the values, published in order")->required();
  pub->add_option("--sensor", sensor, "the sensor's name in each reading")->required();
  pub->add_option("--quantity", quantity, "what is measured")->capture_default_str();
  pub->add_option("--unit", unit, "the unit");
  pub->add_option("--period-ms", period_ms, "time between readings")->capture_default_str()->check(CLI::Range(0, 3600000));
  pub->add_option("--readers", readers, "readers to wait for before publishing")->capture_default_str()->check(CLI::Range(0, 1000));
  pub->add_option("--wait-ms", wait_ms, "how long to wait for them")->capture_default_str()->check(CLI::Range(0, 3600000));

  auto* echo = app.add_subcommand("echo", "print every reading on TOPIC as a JSON line");
  int count = 0;
  double seconds = 0;
  echo->add_option("TOPIC", topic, "the topic")->required();
  echo->add_option("--count", count, "stop after COUNT readings (0: no limit)")->check(CLI::Range(0, 1 << 30));
  echo->add_option("--seconds", seconds, "stop after SECONDS (0: until interrupted)")->check(CLI::Range(0.0, 1e6));

  CLI11_PARSE(app, argc, argv);
  if (auto why = check_topic_name(topic); !why.empty()) {
    std::cerr << "cellvisor-dds: topic \"" << topic << "\": " << why << "\n";
    return 2;
  }
  TopicQos qos;
  qos.reliable = !best_effort;
  qos.transient_local = transient_local;
  if (transient_local) qos.depth = std::max<int>(10, int(values.size()));

  try {
    Participant participant({domain, "cellvisor-dds"});
    if (pub->parsed()) {
      auto writer = participant.writer(topic, qos);
      if (readers > 0 && !writer->wait_for_readers(std::size_t(readers), std::chrono::milliseconds(wait_ms))) {
        std::cerr << "cellvisor-dds: " << writer->matched() << " of " << readers << " reader(s) on \"" << topic
                  << "\" in domain " << domain << " after " << wait_ms << " ms; nothing published\n";
        return 1;
      }
      const std::size_t matched = writer->matched();
      std::uint32_t seq = 0;
      for (std::size_t i = 0; i < values.size(); ++i) {
        if (i > 0 && period_ms > 0) std::this_thread::sleep_for(std::chrono::milliseconds(period_ms));
        Reading r{sensor, quantity, unit, values[i], now_ns(), ++seq};
        if (!writer->write(r)) {
          std::cerr << "cellvisor-dds: reading " << seq << " was not taken by Fast DDS\n";
          return 1;
        }
      }
      if (qos.reliable && !writer->wait_for_acknowledgments(std::chrono::milliseconds(wait_ms)))
        std::cerr << "cellvisor-dds: not every reader acknowledged within " << wait_ms << " ms\n";
      std::cout << "cellvisor-dds: " << values.size() << " reading(s) of " << sensor << " published on \"" << topic
                << "\" to " << matched << " reader(s)\n";
      return 0;
    }
    boost::asio::io_context io;
    int seen = 0;
    auto reader = participant.reader(topic, io.get_executor(), [&](Reading r) {
      nlohmann::json j = {{"sensor", r.sensor}, {"quantity", r.quantity}, {"value", r.value},
                          {"unit", r.unit},     {"stamp_ns", r.stamp_ns}, {"sequence", r.sequence}};
      std::cout << j.dump() << std::endl;
      if (count > 0 && ++seen >= count) io.stop();
    }, qos);
    boost::asio::signal_set signals(io, SIGINT, SIGTERM);
    signals.async_wait([&](const boost::system::error_code&, int) { io.stop(); });
    boost::asio::steady_timer stop(io);
    if (seconds > 0) {
      stop.expires_after(std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(seconds)));
      stop.async_wait([&](const boost::system::error_code& ec) {
        if (!ec) io.stop();
      });
    }
    io.run();
    reader.reset();
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "cellvisor-dds: " << e.what() << "\n";
    return 1;
  }
}
