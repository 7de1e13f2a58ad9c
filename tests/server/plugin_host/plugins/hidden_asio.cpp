// A plugin linked with a version script that exports its entry point only: its copy of
// Boost.Asio keeps per-thread state of its own, which the loader must refuse.
#include "common.hpp"

CELLVISOR_PLUGIN("test_hidden_asio", "1.0.0", CELLVISOR_DEVICE_TYPE("hidden", EchoDevice))
