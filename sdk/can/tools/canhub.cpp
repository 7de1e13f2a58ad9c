// cellvisor-canhub: a socketcand raw-mode server whose buses are virtual wires, so several
// processes (and python-can) share one simulated CAN bus; --bridge joins a hub bus to a real
// SocketCAN interface.
#include <CLI/CLI.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/signal_set.hpp>
#include <cellvisor/can/hub.hpp>
#include <cellvisor/clocks.hpp>
#include <cstdio>
#include <iostream>

int main(int argc, char** argv) {
  CLI::App app{"cellvisor-canhub: shared virtual CAN buses over the socketcand protocol (raw mode)"};
  std::string listen = "127.0.0.1:29536";
  std::vector<std::string> bridges;
  std::uint32_t bitrate = 0;
  std::string log_file;
  bool quiet = false;
  app.add_option("--listen", listen, "HOST:PORT to listen on (port 0 picks a free one)")->capture_default_str();
  app.add_option("--bridge", bridges, "HUBBUS=IFNAME: join hub bus HUBBUS to SocketCAN interface IFNAME (or HUBBUS=URI)");
  app.add_option("--bitrate", bitrate, "bit rate of the hub's wires for the timing model; 0 forwards at once")
      ->capture_default_str();
  app.add_option("--can-log", log_file, "write every frame of every hub bus to FILE in candump log format");
  app.add_flag("--quiet", quiet, "do not report clients coming and going");
  CLI11_PARSE(app, argc, argv);

  const auto colon = listen.rfind(':');
  if (colon == std::string::npos || colon + 1 == listen.size()) {
    std::cerr << "cellvisor-canhub: --listen \"" << listen << "\": expected HOST:PORT\n";
    return 2;
  }
  cellvisor::can::HubOptions options;
  options.host = listen.substr(0, colon);
  if (options.host.size() > 2 && options.host.front() == '[') options.host = options.host.substr(1, options.host.size() - 2);
  try {
    const unsigned long port = std::stoul(listen.substr(colon + 1));
    if (port > 65535) throw std::out_of_range("port");
    options.port = static_cast<std::uint16_t>(port);
  } catch (const std::exception&) {
    std::cerr << "cellvisor-canhub: --listen \"" << listen << "\": the port is not a number from 0 to 65535\n";
    return 2;
  }
  options.bus.bitrate = bitrate;
  options.bus.log_file = log_file;
  options.report = [quiet](const std::string& what) {
    if (!quiet) std::cerr << "cellvisor-canhub: " << what << std::endl;
  };

  boost::asio::io_context io;
  cellvisor::RealClock clock;
  try {
    cellvisor::can::Hub hub(io.get_executor(), clock, options);
    for (const auto& b : bridges) {
      const auto eq = b.find('=');
      if (eq == std::string::npos || eq == 0 || eq + 1 == b.size()) {
        std::cerr << "cellvisor-canhub: --bridge \"" << b << "\": expected HUBBUS=IFNAME\n";
        return 2;
      }
      std::string target = b.substr(eq + 1);
      if (target.find(':') == std::string::npos) target = "socketcan:" + target;
      try {
        hub.bridge(b.substr(0, eq), target);
      } catch (const std::exception& e) {
        std::cerr << "cellvisor-canhub: --bridge \"" << b << "\": " << e.what() << "\n";
        return 1;
      }
      options.report("bridged hub bus " + b.substr(0, eq) + " to " + target);
    }
    const auto ep = hub.local_endpoint();
    // Tests and scripts wait for this line to learn the port.
    std::printf("cellvisor-canhub listening on %s:%u\n", ep.address().to_string().c_str(), unsigned{ep.port()});
    std::fflush(stdout);
    boost::asio::signal_set signals(io, SIGINT, SIGTERM);
    signals.async_wait([&](const boost::system::error_code&, int) {
      hub.close();
      io.stop();
    });
    io.run();
  } catch (const std::exception& e) {
    std::cerr << e.what() << "\n";
    return 1;
  }
  return 0;
}
