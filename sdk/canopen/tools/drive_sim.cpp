// cellvisor-drive-sim: simulated CiA 402 drives on any bus, in real time, for bringing up a
// supervisor or a tool without hardware (typically on a cellvisor-canhub bus).
#include <CLI/CLI.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/signal_set.hpp>
#include <cellvisor/can/bus.hpp>
#include <cellvisor/canopen/simulated_drive.hpp>
#include <cellvisor/clocks.hpp>
#include <cstdio>
#include <iostream>
#include <memory>
#include <vector>

using namespace cellvisor;
using namespace cellvisor::canopen;

int main(int argc, char** argv) {
  CLI::App app{"Simulated CiA 402 drives (CANopen slaves) on a CAN bus"};
  std::string uri;
  std::vector<int> nodes;
  std::string log_file;
  int heartbeat_ms = 0;
  double overcurrent_after = 0;
  bool refuse_enable = false;
  std::uint32_t max_velocity = 200'000;
  std::int32_t min_position = -10'000'000, max_position = 10'000'000;
  app.add_option("--bus", uri, "bus URI: virtual:NAME, socketcan:IFNAME or socketcand:HOST:PORT/BUS")->required();
  app.add_option("--node", nodes, "node id (1..127); repeat for several drives")->required()->check(CLI::Range(1, 127));
  app.add_option("--heartbeat-ms", heartbeat_ms, "producer heartbeat time after boot (0x1017)")->capture_default_str();
  app.add_option("--max-velocity", max_velocity, "max profile velocity 0x607F, increments/s")->capture_default_str();
  app.add_option("--min-position", min_position, "software position limit 0x607D:1")->capture_default_str();
  app.add_option("--max-position", max_position, "software position limit 0x607D:2")->capture_default_str();
  std::int32_t initial_position = 0;
  app.add_option("--initial-position", initial_position, "where the drives stand at power-up, increments")
      ->capture_default_str();
  app.add_option("--overcurrent-after", overcurrent_after, "inject an over-current fault after SECONDS (0: never)");
  app.add_flag("--refuse-enable", refuse_enable, "ignore 'enable operation' (stays switched on)");
  app.add_option("--can-log", log_file, "write every frame to FILE in candump log format");
  int tpdos = 4;
  app.add_option("--tpdos", tpdos, "TPDOs the drive has (0x1800..): fewer than 4 is a reduced PDO set")
      ->capture_default_str()
      ->check(CLI::Range(0, 4));
  std::vector<std::string> refused;
  app.add_option("--refuse-write", refused,
                 "INDEX:SUB[:ABORT] (hexadecimal): answer SDO writes of that object with the abort code "
                 "(default 06090030, value out of range); repeat for several");
  CLI11_PARSE(app, argc, argv);

  std::vector<SimulatedDriveOptions::RefusedWrite> refused_writes;
  for (const auto& r : refused) {
    SimulatedDriveOptions::RefusedWrite w;
    const auto c1 = r.find(':');
    const auto c2 = c1 == std::string::npos ? std::string::npos : r.find(':', c1 + 1);
    try {
      if (c1 == std::string::npos) throw std::invalid_argument("no sub-index");
      std::size_t used = 0;
      const std::string idx = r.substr(0, c1), sub = r.substr(c1 + 1, c2 == std::string::npos ? std::string::npos : c2 - c1 - 1);
      const auto i = std::stoul(idx, &used, 16);
      if (used != idx.size() || i > 0xFFFF) throw std::invalid_argument("index");
      const auto sb = std::stoul(sub, &used, 16);
      if (used != sub.size() || sb > 0xFF) throw std::invalid_argument("sub-index");
      w.index = std::uint16_t(i);
      w.sub = std::uint8_t(sb);
      if (c2 != std::string::npos) {
        const std::string code = r.substr(c2 + 1);
        const auto a = std::stoull(code, &used, 16);
        if (used != code.size() || a > 0xFFFFFFFFull) throw std::invalid_argument("abort code");
        w.abort_code = std::uint32_t(a);
      }
    } catch (const std::exception&) {
      std::cerr << "cellvisor-drive-sim: --refuse-write " << r
                << ": expected INDEX:SUB[:ABORT] in hexadecimal, as in 6065:00:06090030\n";
      return 2;
    }
    refused_writes.push_back(w);
  }

  boost::asio::io_context io;
  RealClock clock;
  can::BusOptions bo;
  bo.log_file = log_file;
  std::vector<std::unique_ptr<can::Bus>> buses;
  std::vector<std::unique_ptr<SimulatedDrive>> drives;
  try {
    for (int n : nodes) {
      buses.push_back(can::open_bus(uri, io.get_executor(), clock, bo));
      SimulatedDriveOptions o;
      o.node = NodeId(n);
      o.heartbeat_ms = std::uint16_t(heartbeat_ms);
      o.max_velocity = max_velocity;
      o.min_position = min_position;
      o.max_position = max_position;
      o.tpdo_count = tpdos;
      o.initial_position = initial_position;
      o.refused_writes = refused_writes;
      drives.push_back(std::make_unique<SimulatedDrive>(*buses.back(), clock, io.get_executor(), o));
      drives.back()->set_refuse_enable(refuse_enable);
    }
  } catch (const std::exception& e) {
    std::cerr << "cellvisor-drive-sim: " << e.what() << "\n";
    return 1;
  }
  // A drive boots when its bus is up, so its boot-up frame is not lost while connecting.
  for (std::size_t i = 0; i < drives.size(); ++i) {
    auto* drive = drives[i].get();
    auto* bus = buses[i].get();
    auto boot = [drive, bus, &uri] {
      if (drive->powered()) return;
      drive->power_on();
      std::printf("cellvisor-drive-sim: node %d booted on %s\n", int(drive->node()), uri.c_str());
      std::fflush(stdout);
      (void)bus;
    };
    bus->on_state([boot, drive](can::BusState s, const std::string& detail) {
      if (s == can::BusState::active) boot();
      else if (s == can::BusState::disconnected) {
        std::cerr << "cellvisor-drive-sim: node " << int(drive->node()) << ": bus " << detail << "\n";
        drive->power_off();
      }
    });
    if (bus->state() == can::BusState::active) boot();
  }
  Timer overcurrent(clock, io.get_executor());
  if (overcurrent_after > 0)
    overcurrent.start_after(from_seconds(overcurrent_after), [&] {
      for (auto& d : drives) d->inject_overcurrent();
      std::printf("cellvisor-drive-sim: over-current injected\n");
      std::fflush(stdout);
    });
  boost::asio::signal_set signals(io, SIGINT, SIGTERM);
  signals.async_wait([&](const boost::system::error_code&, int) {
    for (auto& d : drives) d->power_off();
    for (auto& b : buses) b->close();
    io.stop();
  });
  io.run();
  return 0;
}
