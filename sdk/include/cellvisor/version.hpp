#pragma once

namespace cellvisor {
inline constexpr const char* kSdkVersion = "0.1.0";
}
