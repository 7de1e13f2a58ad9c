// The world the API fuzz targets run in: the small cell of the API tests (tests/integration/
// api_cell.json) on its real sim_device plugin, in virtual time, made once per process.
#pragma once

#include <spdlog/spdlog.h>

#include <boost/asio/io_context.hpp>
#include <cellvisor/clocks.hpp>
#include <cellvisor/server/api/server.hpp>
#include <cellvisor/server/api/tokens.hpp>
#include <cellvisor/server/cell.hpp>
#include <cellvisor/server/plugin_registry.hpp>
#include <cellvisor/server/supervisor.hpp>
#include <cstdio>
#include <cstdlib>
#include <memory>

#include "support/virtual_time.hpp"

namespace cellvisor::fuzz {

struct ApiWorld {
  boost::asio::io_context io;
  VirtualClock clock;
  server::PluginRegistry plugins;
  std::unique_ptr<server::Supervisor> sup;

  ApiWorld() {
    spdlog::set_level(
        spdlog::level::off);  // millions of inputs, each logged, would drown the output
    plugins.load(std::string(CELLVISOR_PLUGIN_DIR) + "/cellvisor_sim_device.so");
    sup = std::make_unique<server::Supervisor>(
        io, clock, plugins,
        server::load_cell(std::string(CELLVISOR_SOURCE_DIR) + "/tests/integration/api_cell.json"));
    if (!sup->prepare().empty()) {
      std::fputs("fuzz: the API test cell does not prepare\n", stderr);
      std::abort();
    }
    sup->bring_up();
    settle();
  }

  // Lets the cell run (in virtual time) until nothing is left to do or a second of cell time.
  void settle() {
    test::run_virtual_until(
        io, clock, [] { return false; }, clock.now() + std::chrono::seconds(1));
  }

  // Back to Idle in Production, whatever an input did (e-stop, manual mode, a run).
  void reset() {
    using server::packml::Command;
    using server::packml::State;
    for (int i = 0;
         i < 4 && (sup->state() != State::Idle || sup->mode() != server::packml::Mode::Production);
         ++i) {
      switch (sup->state()) {
        case State::Aborted:
          sup->command(Command::Clear);
          break;
        case State::Stopped:
        case State::Complete:
          sup->command(Command::Reset);
          break;
        case State::Idle:
          break;
        default:
          sup->command(Command::Abort);
          break;
      }
      settle();
      if (sup->state() == State::Idle || sup->state() == State::Stopped)
        sup->set_mode(server::packml::Mode::Production);
    }
  }

  static server::api::TokenStore tokens() {
    using server::api::Role;
    using server::api::sha256_hex;
    server::api::TokenStore t;
    t.add(Role::Observer, sha256_hex("observer-secret-1"), "fuzz observer");
    t.add(Role::Operator, sha256_hex("operator-secret-2"), "fuzz operator");
    t.add(Role::Admin, sha256_hex("admin-secret-3"), "fuzz admin");
    return t;
  }
};

}  // namespace cellvisor::fuzz
