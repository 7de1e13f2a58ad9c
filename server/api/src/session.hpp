// What the method handlers see of a connection, and the event filter of a subscription.
#pragma once

#include <cellvisor/server/api/tokens.hpp>
#include <cellvisor/server/supervisor.hpp>
#include <cstdint>
#include <map>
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

  // Replies leave in the order their places were taken, each as soon as every earlier place
  // is filled; a place filled with an empty text sends nothing (a notification's).
  std::uint64_t take_reply_place() { return next_place_++; }
  void fill_reply_place(std::uint64_t place, std::string line) {
    if (place == next_out_ && waiting_.empty()) {  // the usual case: nothing held back
      ++next_out_;
      if (!line.empty() && open()) send_reply(std::move(line));
      replies_moved();
      return;
    }
    waiting_.emplace(place, std::move(line));
    while (!waiting_.empty() && waiting_.begin()->first == next_out_) {
      std::string text = std::move(waiting_.begin()->second);
      waiting_.erase(waiting_.begin());
      ++next_out_;
      if (!text.empty() && open()) send_reply(std::move(text));
    }
    replies_moved();
  }
  // Places taken and not yet sent: requests still being answered or waiting behind one.
  std::uint64_t replies_outstanding() const { return next_place_ - next_out_; }

  Role role = Role::None;
  bool authenticated = false;  // presented a token
  std::string label;           // the grant's label, for logs
  std::string peer;            // address:port, for logs
  std::optional<EventFilter> subscription;

 protected:
  // After fill_reply_place: a connection that stopped reading for too many outstanding
  // replies may read again.
  virtual void replies_moved() {}

 private:
  std::uint64_t next_place_ = 0, next_out_ = 0;
  std::map<std::uint64_t, std::string> waiting_;  // filled, held behind an earlier place
};

}  // namespace cellvisor::server::api
