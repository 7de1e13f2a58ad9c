// The CANopen master of one bus: NMT with boot-up detection, heartbeat consumer per node and
// the master's own heartbeat, an SDO client (one transfer at a time per node, the rest queued,
// per-node timeouts; an upload whose answer does not come is asked again, a download never), PDO
// configuration through SDO, PDO send and receive, SYNC and EMCY. Everything runs on the executor
// given at construction and waits through the cell's Clock; every handler is called there, exactly
// once per request.
#pragma once

#include <boost/asio/any_io_executor.hpp>
#include <cellvisor/can/bus.hpp>
#include <cellvisor/canopen/pdo.hpp>
#include <cellvisor/canopen/protocol.hpp>
#include <cellvisor/clock.hpp>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

namespace cellvisor::canopen {

// The outcome of an asynchronous request. code is a short word ("timeout", "sdo_abort",
// "refused", "fault", "boot_timeout"); message says what, naming the node and object.
struct Status {
  std::string code;
  std::string message;
  std::uint32_t abort_code = 0;  // for sdo_abort and local SDO failures

  bool ok() const { return code.empty(); }
  explicit operator bool() const { return ok(); }
  static Status success() { return {}; }
  static Status failure(std::string code, std::string message, std::uint32_t abort = 0) {
    return {std::move(code), std::move(message), abort};
  }
};

using DoneHandler = std::function<void(const Status&)>;
using ReadHandler = std::function<void(const Status&, std::vector<std::uint8_t>)>;

struct NodeEvent {
  enum class Kind {
    boot_up,            // the node sent its boot-up frame
    heartbeat_lost,     // no heartbeat within the consumer timeout
    heartbeat_resumed,  // heartbeats again after a loss
    state_changed,      // the NMT state in its heartbeat changed
    emergency,          // an EMCY frame
  };
  Kind kind;
  NodeId node = 0;
  NmtState state = NmtState::boot_up;
  Emergency emergency{};
  std::string message;  // in words: "node 3: heartbeat lost (none within 300 ms)"
};
const char* to_string(NodeEvent::Kind k);

struct MasterOptions {
  NodeId node_id = 0x7F;                                      // the master's own heartbeat id
  Duration sdo_timeout = std::chrono::milliseconds(500);      // default for every node
  Duration boot_timeout = std::chrono::seconds(5);            // default for wait_boot
  // How often an SDO upload (a read) is sent again after a timeout before it fails; a download
  // (a write) is never sent again (docs/canopen.md, "SDO").
  unsigned sdo_upload_retries = 2;
};

using SubscriptionId = std::uint64_t;

class Master {
 public:
  Master(can::Bus& bus, Clock& clock, boost::asio::any_io_executor ex, MasterOptions options = {});
  ~Master();
  Master(const Master&) = delete;
  Master& operator=(const Master&) = delete;

  can::Bus& bus();
  Clock& clock();
  boost::asio::any_io_executor executor();
  const MasterOptions& options() const;

  // ---- the bus ----
  // Completes once the bus carries frames (active, or error-warning/passive): at once if it
  // does, else at its next such notification
  // (a socketcand session that is still connecting or reconnecting drops what it is given, so
  // a bring-up must not send before), or "bus" after timeout naming the bus and why it is down.
  void when_bus_open(DoneHandler done, Duration timeout);

  // ---- NMT ----
  void nmt(NmtCommand command, NodeId node);  // node 0: all nodes
  // Completes with the node's next boot-up, or "boot_timeout" after timeout (0: options().boot_timeout).
  void wait_boot(NodeId node, DoneHandler done, Duration timeout = Duration::zero());
  // Reset node and wait for its boot-up.
  void reset_node(NodeId node, DoneHandler done, Duration timeout = Duration::zero());
  // The state from the node's last boot-up or heartbeat, if one was seen.
  std::optional<NmtState> node_state(NodeId node) const;

  // ---- heartbeat ----
  // Sends the master's heartbeat (0x700 + node_id, operational) every period; zero stops it.
  void produce_heartbeat(Duration period);
  // Expects a heartbeat of node at least every timeout, counting from now; stop_monitoring ends it.
  void monitor_heartbeat(NodeId node, Duration timeout);
  void stop_monitoring(NodeId node);
  bool heartbeat_lost(NodeId node) const;

  SubscriptionId on_event(std::function<void(const NodeEvent&)> handler);
  void remove_event_handler(SubscriptionId id);

  // ---- SDO ----
  void set_sdo_timeout(NodeId node, Duration timeout);
  Duration sdo_timeout(NodeId node) const;
  void sdo_upload(NodeId node, std::uint16_t index, std::uint8_t sub, ReadHandler done);
  void sdo_download(NodeId node, std::uint16_t index, std::uint8_t sub, std::vector<std::uint8_t> data,
                    DoneHandler done);
  // An integer of size bytes (1, 2, 4, 8), little-endian.
  void sdo_write(NodeId node, std::uint16_t index, std::uint8_t sub, std::uint64_t value, std::size_t size,
                 DoneHandler done);
  // Reads an integer; the value is the raw little-endian bytes zero-extended.
  void sdo_read(NodeId node, std::uint16_t index, std::uint8_t sub,
                std::function<void(const Status&, std::uint64_t)> done);
  std::size_t sdo_queue_length(NodeId node) const;  // requests waiting, with the one under way

  // ---- PDO ----
  // Writes one PDO's parameters: disable, clear the mapping, map, count, type, inhibit and
  // event timer (TPDO), enable. The node should be pre-operational.
  void configure_pdo(NodeId node, const PdoConfig& config, DoneHandler done);
  // Reads a PDO's communication and mapping parameters back.
  void read_pdo(NodeId node, bool transmit, int number, std::function<void(const Status&, PdoConfig)> done);
  SubscriptionId on_pdo(std::uint32_t cob_id, std::function<void(const can::Frame&)> handler);
  void remove_pdo_handler(SubscriptionId id);
  void send_pdo(std::uint32_t cob_id, std::span<const std::uint8_t> data);

  // ---- SYNC ----
  // Sends SYNC every period; right after each SYNC the sync handlers run, and the set-points
  // they send in synchronous RPDOs are latched by the drives at the next SYNC (CiA 301's
  // synchronous window): one period of latency, the same every cycle. Zero stops.
  void start_sync(Duration period);
  void stop_sync();
  Duration sync_period() const;
  std::uint64_t sync_count() const;
  // SYNC slots skipped because the event loop was more than a period late (real time only).
  std::uint64_t sync_overruns() const;
  SubscriptionId on_sync(std::function<void(std::uint64_t count)> after_sync);
  void remove_sync_handler(SubscriptionId id);

  // Every frame the master receives, after it has handled it (for tools that trace traffic).
  SubscriptionId on_frame(std::function<void(const can::Frame&)> handler);
  void remove_frame_handler(SubscriptionId id);

 private:
  struct Impl;
  std::shared_ptr<Impl> impl_;
};

// "0x6041:00"
std::string object_name(std::uint16_t index, std::uint8_t sub);

}  // namespace cellvisor::canopen
