// The demo's default cell in-process, as bench_demo_cell and an embedding program run it: both
// robots' and the stage's drives on a virtual CAN bus that the plugins made. Everything is
// destroyed and the plugins unloaded before the process exits; the exit must then find
// nothing that belongs to an unloaded plugin (a crash at exit fails the test).
#include <gtest/gtest.h>
#include <spdlog/spdlog.h>

#include <cellvisor/clocks.hpp>
#include <cellvisor/server/supervisor.hpp>

#include "support/virtual_time.hpp"

using namespace cellvisor;
using namespace cellvisor::server;

TEST(DemoCellUnload, PluginsUnloadedBeforeExitLeaveNothingBehind) {
  spdlog::set_level(spdlog::level::warn);
  {
    PluginRegistry plugins;
    for (const char* p : {"modular_robot", "linear_stage"})
      plugins.load(std::string(CELLVISOR_PLUGIN_DIR) + "/cellvisor_" + p + ".so");
    boost::asio::io_context io;
    VirtualClock clock;
    Supervisor sup(io, clock, plugins,
                   load_cell(std::string(CELLVISOR_SOURCE_DIR) + "/cells/light-machining-real.json",
                             {{"workpieces", 1}}));
    ASSERT_TRUE(sup.prepare().empty());
    sup.bring_up();
    ASSERT_TRUE(test::run_virtual_until(io, clock, [&] { return sup.state() == packml::State::Idle; }))
        << sup.state_reason();
    EXPECT_EQ(sup.devices_json().size(), 3u);
  }
}
