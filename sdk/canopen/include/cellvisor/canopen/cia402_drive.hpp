// A CiA 402 drive seen from the master: configure (heartbeats both ways, PDOs, NMT start),
// walk the power state machine, set the mode, move in Profile Position, stream Cyclic
// Synchronous Position set-points, and report state, position, velocity, following error and
// faults. Every refusal or timeout is a Status naming the drive, its state and the object.
//
// configure() first finds out which PDOs the drive has (from its EDS when one is given, else
// by reading 0x1800.. and 0x1400.. by SDO; an abort 0x06020000 means "not there") and lays the
// feedback out over them. With three TPDOs or more:
//   TPDO1 statusword 0x6041                              on change (event timer as a keep-alive)
//   TPDO2 position actual 0x6064, velocity actual 0x606C  every SYNC if sync_tpdo, else timed
//   TPDO3 following error actual 0x60F4, mode display 0x6061   timed
// with two, the mode display joins the statusword and the following error is polled by SDO;
// with one, it carries statusword, position and mode display, the rest is polled; with none
// everything is polled. An object the EDS marks as not PDO-mappable is polled too, one it
// lacks is left out. A PDO whose mapping the drive refuses (an SDO abort, as from a drive with a
// fixed mapping) is left out and the layout made again without it, down to polling everything.
// feedback_plan() says in words what was chosen, feedback_fallback() what was refused.
//   RPDO (the first the drive has) target position 0x607A  latched at each SYNC (CSP only)
// Controlword writes go by SDO: each one is confirmed and never repeated.
#pragma once

#include <cellvisor/canopen/cia402.hpp>
#include <cellvisor/canopen/eds.hpp>
#include <cellvisor/canopen/master.hpp>
#include <memory>
#include <optional>
#include <string>

namespace cellvisor::canopen {

struct Cia402Options {
  std::string name;  // how errors name the drive ("robotA.joint3"); empty: "drive <node>"
  Duration state_timeout = std::chrono::milliseconds(1000);  // for each power-state transition
  Duration move_timeout = std::chrono::seconds(60);          // for a PP move to reach its target
  std::uint16_t heartbeat_ms = 100;         // the drive's heartbeat (0x1017)
  std::uint16_t heartbeat_timeout_ms = 350; // master's consumer timeout for it
  // The drive's consumer time for the master's heartbeat (0x1016:1); 0 leaves it off. The
  // master must produce its heartbeat (Master::produce_heartbeat) at a shorter period.
  std::uint16_t master_heartbeat_timeout_ms = 500;
  std::uint16_t feedback_ms = 10;           // TPDO2/3 period when not tied to SYNC
  bool sync_tpdo = false;                   // TPDO2 every SYNC (for CSP at a fixed cycle)
  std::optional<Duration> sdo_timeout;      // per-node SDO timeout; unset keeps the master's
  // The drive's EDS: which PDOs it has and which objects map are taken from it instead of
  // asked of the drive.
  std::shared_ptr<const Eds> eds;
  std::uint16_t poll_ms = 50;               // SDO polling period of what no PDO carries
};

class Cia402Drive {
 public:
  Cia402Drive(Master& master, NodeId node, Cia402Options options = {});
  ~Cia402Drive();
  Cia402Drive(const Cia402Drive&) = delete;
  Cia402Drive& operator=(const Cia402Drive&) = delete;

  // Pre-operational, heartbeats, PDOs, operational; then waits for the first statusword.
  void configure(DoneHandler done);
  // Walks to operation enabled from wherever the drive is (a fault must be reset first).
  void enable(DoneHandler done);
  // Shutdown: to ready to switch on (power stage off).
  void disable(DoneHandler done);
  void quick_stop(DoneHandler done);
  void fault_reset(DoneHandler done);
  // Writes 0x6060 and waits for 0x6061 to confirm it.
  void set_mode(cia402::Mode mode, DoneHandler done);
  // Profile Position to an absolute target; velocity 0 keeps the drive's 0x6081. Completes at
  // "target reached", with position() read from the drive (0x6064) at that moment, or fails on
  // a fault, a refusal or move_timeout.
  void move_pp(std::int32_t target, std::uint32_t velocity, DoneHandler done);
  // Reads the position actual value (0x6064) by SDO; position() is then that value. For a result
  // that must name where the axis stands, not where the last feedback PDO saw it.
  void read_position(std::function<void(const Status&, std::int32_t)> done);
  // Cyclic Synchronous Position: sets mode 8 and sends the set-point after every SYNC of the
  // master (which must run SYNC); the drive takes it at the following SYNC. The set-point
  // starts at the actual position.
  void start_csp(DoneHandler done);
  void set_target(std::int32_t position);
  void stop_csp();
  bool csp_active() const;

  // How the last configure() laid out the feedback, in words: "TPDO1 statusword 0x6041 on
  // change; TPDO2 ...; by SDO every 50 ms: following error actual 0x60F4 (the drive has 2
  // TPDOs); RPDO1 target position 0x607A at each SYNC". Empty before configure().
  const std::string& feedback_plan() const;
  // What the drive refused to map in the last configure(), in words ("the drive refused the PDO
  // mapping of TPDO1 (SDO download 0x1A00:00 aborted by the node: ... (0x06010002)); ...; what
  // those PDOs were to carry is polled by SDO"); empty
  // when every PDO of the plan was taken. A refused PDO is left out and the plan made without
  // it, so a drive with a fixed mapping still runs, on SDO polling.
  const std::string& feedback_fallback() const;

  NodeId node() const;
  const std::string& name() const;
  cia402::State state() const;
  std::uint16_t statusword() const;
  cia402::Mode mode() const;
  std::int32_t position() const;
  std::int32_t velocity() const;
  std::int32_t following_error() const;
  std::int32_t target() const;  // the CSP set-point last sent
  bool heartbeat_lost() const;
  std::optional<Emergency> last_emergency() const;
  // Called when the drive faults (EMCY with an error, fault state, heartbeat lost), in words.
  void on_fault(std::function<void(const Status&)> handler);
  // Called after every statusword or feedback update.
  void on_update(std::function<void()> handler);

 private:
  struct Impl;
  std::shared_ptr<Impl> impl_;
};

}  // namespace cellvisor::canopen
