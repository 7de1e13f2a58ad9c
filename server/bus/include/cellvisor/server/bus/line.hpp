// A line of cells on DDS: the transport of a cell's handovers (the cell file's "handovers",
// docs/distributed.md). For an outgoing handover it writes every pending workpiece
// (Supervisor::pending_handovers) on rt/<name>, again every `resend` until the receiving cell's
// acknowledgement comes back on rt/<name>/ack; for an incoming one it reads rt/<name>, hands each
// workpiece to the supervisor (Supervisor::hand_in, which journals it first) and acknowledges
// what the supervisor accepted or already had. Reliable QoS carries the samples; the ids, the
// journal on both sides and the acknowledgements make each workpiece arrive exactly once
// however either cell is restarted.
//
// Everything it does to the supervisor runs on the supervisor's thread (posted to `io`).
#pragma once

#include <boost/asio/io_context.hpp>
#include <cellvisor/server/bus/cell_bus.hpp>
#include <chrono>
#include <memory>
#include <string>

namespace cellvisor::server {
class Supervisor;
}

namespace cellvisor::server::bus {

struct LineOptions {
  int domain = 0;  // the DDS domain id (0 to 232)
  // How long a workpiece goes unacknowledged before it is sent again.
  std::chrono::milliseconds resend{500};
};

// The DDS topic of a handover: "rt/" + its name ("line/inspection/in" -> "rt/line/inspection/in").
std::string handover_topic(const std::string& name);

class LineLink {
 public:
  // Joins the domain, in the cell's partition, with the topics of the cell's handovers; throws
  // BusError when Fast DDS refuses. A reloaded cell's handovers are followed.
  LineLink(boost::asio::io_context& io, Supervisor& sup, LineOptions options);
  ~LineLink();
  LineLink(const LineLink&) = delete;
  LineLink& operator=(const LineLink&) = delete;

 private:
  struct Impl;
  std::shared_ptr<Impl> impl_;
};

}  // namespace cellvisor::server::bus
