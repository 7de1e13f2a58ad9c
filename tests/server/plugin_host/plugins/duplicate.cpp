#include "common.hpp"

CELLVISOR_PLUGIN("test_duplicate", "1.0.0", CELLVISOR_DEVICE_TYPE("echo", EchoDevice))
