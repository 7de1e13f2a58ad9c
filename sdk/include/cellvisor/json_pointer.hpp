// A JSON Pointer's reference token (RFC 6901): a member name with "~" written "~0" and "/"
// written "~1", so "/net/places/<token>" locates the member whatever its name holds. Used by
// every located error, in the server and in the SDK's file readers.
#pragma once

#include <string>

namespace cellvisor {

inline std::string json_pointer_token(const std::string& name) {
  std::string out;
  out.reserve(name.size());
  for (char c : name) {
    if (c == '~')
      out += "~0";
    else if (c == '/')
      out += "~1";
    else
      out += c;
  }
  return out;
}

}  // namespace cellvisor
