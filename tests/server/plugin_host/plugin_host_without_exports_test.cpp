// A program that loads plugins without exporting its own symbols (no --export-dynamic) has its
// own copy of Boost.Asio's per-thread state and each plugin another: the loader sees it and
// refuses the plugin with words, where loading it would crash at the first completed read.
#include <gtest/gtest.h>

#include <cellvisor/server/plugin_registry.hpp>

TEST(PluginHostWithoutExports, RefusesAPluginItCannotShareAsioWith) {
  cellvisor::server::PluginRegistry r;
  const std::string file = std::string(TEST_PLUGIN_DIR) + "/cellvisor_test_socket_io.so";
  try {
    r.load(file);
    FAIL() << "loaded " << file;
  } catch (const cellvisor::server::PluginError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(file + ": its Boost.Asio keeps a private copy of Asio's per-thread state"),
              std::string::npos)
        << what;
    EXPECT_NE(what.find("--export-dynamic"), std::string::npos) << what;
  }
  EXPECT_FALSE(r.has_type("tcp_reader"));
}
