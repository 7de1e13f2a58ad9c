#include "common.hpp"

class OtherDevice : public EchoDevice {};

CELLVISOR_PLUGIN("test_good", "1.2.3", CELLVISOR_DEVICE_TYPE("echo", EchoDevice),
                 CELLVISOR_DEVICE_TYPE("other", OtherDevice))
