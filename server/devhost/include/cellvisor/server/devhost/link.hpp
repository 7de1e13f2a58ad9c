// The DDS link between a device host and the proxy of its device in the supervisor: one Fast DDS
// participant with a writer and a reader of HostMessage (idl/HostMessage.idl) on the host's two
// topics. Both writers assert their liveliness automatically with a bounded lease, so either end
// knows within the lease that the other is gone (killed, hung machine, cable pulled).
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>

namespace eprosima::fastdds::dds {
class DomainParticipantQos;
}

namespace cellvisor::server::devhost {

using Json = nlohmann::json;

// The largest message body (JSON text); a larger one is refused on both ends.
inline constexpr std::size_t kMaxBody = std::size_t(1) << 20;

struct Message {
  std::uint64_t sender = 0;  // the sending process's instance number
  std::uint64_t seq = 0;     // a request's number; a reply carries its request's
  std::string kind;
  Json body = Json::object();
};

enum class End { host, proxy };

struct LinkOptions {
  int domain = 0;          // the DDS domain, 0 to 232
  std::string host;        // the host's name (check_host_name)
  // How long a silent peer is still taken as alive. Liveliness is asserted every quarter of it.
  std::chrono::milliseconds lease{1000};
  std::string partition;   // the DDS partition both ends write and read in ("": the default)
};

class LinkError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// What is wrong with a host name (letters, digits, '_', '-', '.', 1 to 64 of them), or "".
std::string check_host_name(const std::string& name);

// Makes the Fast DDS XML profiles file `file` this process's DDS configuration (--dds-profile):
// its default participant profile (is_default_profile="true": transports, discovery, DDS
// Security) applies to every participant created after (device-host links, the cell bus, DDS
// sensors), and to the device hosts this process starts (FASTRTPS_DEFAULT_PROFILES_FILE). Throws
// LinkError for a file that is missing, not a regular file, or that Fast DDS refuses.
void use_dds_profile(const std::string& file);

// The transports of a participant whose ends restart (device hosts, the cells of a line): UDPv4
// only, unless a profile chose the transports. A process restarted after a crash takes the dead
// one's participant id, and with it its shared-memory port, which Fast DDS 2.9's peers keep
// using stale for seconds (messages to the new process were lost for 10 s and more); over
// loopback UDP costs a few microseconds per message.
void use_restart_safe_transports(eprosima::fastdds::dds::DomainParticipantQos& qos);
// The topics of a host: "cellvisor/devhost/<name>/request" and ".../reply".
std::string request_topic(const std::string& host);
std::string reply_topic(const std::string& host);

class Link {
 public:
  // on_message gets every well-formed message from the other end; on_peer is told when the
  // other end becomes alive (its writer asserts liveliness and our writer reaches its reader)
  // or stops being alive. Both run on Fast DDS's threads: take what is needed and return.
  Link(End end, LinkOptions options, std::function<void(Message)> on_message,
       std::function<void(bool alive)> on_peer);
  ~Link();
  Link(const Link&) = delete;
  Link& operator=(const Link&) = delete;

  // This process's instance number (random, new at every start), sent with every message.
  std::uint64_t instance() const;
  // False if the body is too large or Fast DDS did not take the message.
  bool send(const std::string& kind, std::uint64_t seq, const Json& body);
  bool peer_alive() const;
  // Blocks until the peer is alive; false on timeout.
  bool wait_for_peer(std::chrono::milliseconds timeout);
  // Blocks until every matched reader acknowledged what was sent; false on timeout.
  bool flush(std::chrono::milliseconds timeout);

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace cellvisor::server::devhost
