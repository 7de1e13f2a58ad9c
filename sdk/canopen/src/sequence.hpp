// The SDK's own code uses the public step runner under its older names.
#pragma once

#include <cellvisor/canopen/sequence.hpp>

namespace cellvisor::canopen::detail {
using canopen::Step;
using canopen::run_steps;
}  // namespace cellvisor::canopen::detail
