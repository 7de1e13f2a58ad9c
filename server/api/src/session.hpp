// What the method handlers see of a connection, and the event filter of a subscription.
#pragma once

#include <cellvisor/server/api/tokens.hpp>
#include <cellvisor/server/supervisor.hpp>
#include <optional>
#include <set>
#include <string>

namespace cellvisor::server::api {

struct EventFilter {
  // Empty: everything. A kind matches itself and the kinds below it ("step" matches
  // "step.start"); a device or transition matches events naming it in data.
  std::set<std::string, std::less<>> kinds, devices, transitions;

  bool matches(const Event& e) const;
  Json to_json() const;
};

class Session {
 public:
  virtual ~Session() = default;
  // Queues one reply line (without newline); replies are never dropped.
  virtual void send_reply(std::string line) = 0;
  virtual bool open() const = 0;

  Role role = Role::None;
  bool authenticated = false;  // presented a token
  std::string label;           // the grant's label, for logs
  std::string peer;            // address:port, for logs
  std::optional<EventFilter> subscription;
};

}  // namespace cellvisor::server::api
