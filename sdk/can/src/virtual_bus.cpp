// virtual:<name> — every endpoint of one name in this process is on one wire. With a bit rate,
// a frame occupies the wire for its length in bits, queued frames win arbitration by
// identifier as on a real bus, and receivers get a frame when its last bit has gone by.
#include <boost/asio/post.hpp>
#include <deque>
#include <map>
#include <mutex>

#include "backends.hpp"

namespace cellvisor::can::detail {
namespace {

class VirtualBus;

struct Wire : std::enable_shared_from_this<Wire> {
  std::string name;
  std::vector<VirtualBus*> endpoints;
  VirtualBus* transmitting = nullptr;
  bool arbitration_posted = false;
  // Busy intervals of the last second, for the load figure.
  std::deque<std::pair<TimePoint, TimePoint>> busy;

  void kick(const boost::asio::any_io_executor& ex);
  void arbitrate();
  void remove(VirtualBus* ep);
  double load(TimePoint now);
  void prune(TimePoint now) {
    while (!busy.empty() && busy.front().second <= now - std::chrono::seconds(1)) busy.pop_front();
  }
};

}  // namespace

// The wires of the process. Device plugins each carry their own copy of this library, so the
// registry is a vague-linkage object with default visibility: the dynamic linker makes it one
// object for every copy (a GNU unique symbol), and a virtual: name is one wire across plugins.
// A program that links the library itself and loads plugins shares it with them because it
// exports its symbols (cellvisor::plugin_host links it with --export-dynamic). Wires are stored type-erased because Wire is
// internal to each copy (identical in all copies of one SDK version).
struct __attribute__((visibility("default"))) VirtualWireRegistry {
  std::mutex mutex;
  std::map<std::string, std::weak_ptr<void>> wires;
};
__attribute__((visibility("default"))) inline VirtualWireRegistry& virtual_wire_registry() {
  static VirtualWireRegistry registry;
  return registry;
}

namespace {

std::shared_ptr<Wire> join_wire(const std::string& name) {
  auto& registry = virtual_wire_registry();
  std::lock_guard lock(registry.mutex);
  if (auto it = registry.wires.find(name); it != registry.wires.end()) {
    if (auto w = it->second.lock()) return std::static_pointer_cast<Wire>(w);
  }
  // The last reference gone, the wire takes its entry out of the registry. The entry's control
  // block belongs to the copy of this library that made the wire, and that copy may be a plugin
  // unloaded before the registry is destroyed at exit: no entry may outlive its wire.
  std::shared_ptr<Wire> w(new Wire, [](Wire* dead) {
    {
      auto& r = virtual_wire_registry();
      std::lock_guard guard(r.mutex);
      // A wire of the same name made since (the entry replaced) stays.
      if (auto it = r.wires.find(dead->name); it != r.wires.end() && it->second.expired())
        r.wires.erase(it);
    }
    delete dead;
  });
  w->name = name;
  registry.wires[name] = w;
  return w;
}

// Arbitration order: the identifier as the wire sends it, 11-bit ids aligned with the top of
// 29-bit ones, and a standard frame beating an extended one with the same base identifier.
std::uint64_t arbitration_key(const Frame& f) {
  if (f.extended) return (std::uint64_t{f.id} << 2) | 1U | (f.rtr ? 2U : 0U);
  return (std::uint64_t{f.id} << 20) | (f.rtr ? 2U : 0U);
}

class VirtualBus final : public Bus {
 public:
  VirtualBus(std::string uri, std::string name, boost::asio::any_io_executor ex, Clock& clock,
             const BusOptions& options)
      : uri_(std::move(uri)), ex_(std::move(ex)), clock_(clock), options_(options),
        wire_(join_wire(name)), tx_timer_(clock, ex_) {
    wire_->endpoints.push_back(this);
    core_.set_state(BusState::active, "");
  }
  ~VirtualBus() override { close(); }

  const std::string& uri() const override { return uri_; }

  void send(const Frame& frame) override {
    check_frame(uri_, frame);
    if (closed_) {
      ++core_.stats.tx_dropped;
      return;
    }
    if (options_.bitrate == 0) {
      ++core_.stats.tx_frames;
      deliver_to_others(frame);
      return;
    }
    if (txq_.size() >= options_.tx_queue_length) {
      ++core_.stats.tx_dropped;
      return;
    }
    txq_.push_back(frame);
    wire_->kick(ex_);
  }

  void on_receive(ReceiveHandler handler) override { core_.add_receiver(std::move(handler)); }
  void on_state(StateHandler handler) override { core_.add_state_handler(std::move(handler)); }
  BusState state() const override { return core_.state(); }
  std::string state_detail() const override { return core_.detail(); }
  BusStatistics statistics() const override {
    BusStatistics s = core_.stats;
    if (options_.bitrate != 0 && wire_) s.load = wire_->load(clock_.now());
    return s;
  }

  void close() override {
    if (closed_) return;
    closed_ = true;
    *alive_ = false;
    tx_timer_.cancel();
    txq_.clear();
    wire_->remove(this);
    core_.set_state(BusState::disconnected, "closed");
    core_.clear_handlers();
  }

  // Wire side.
  bool has_pending() const { return !txq_.empty(); }
  const Frame& next() const { return txq_.front(); }
  const boost::asio::any_io_executor& executor() const { return ex_; }

  void start_transmission() {
    const Frame& f = txq_.front();
    const std::uint32_t bits = frame_bits(f, options_.stuffing);
    const auto length = Duration(static_cast<Duration::rep>(
        (static_cast<long double>(bits) * 1e9L) / static_cast<long double>(options_.bitrate)));
    const TimePoint start = clock_.now();
    wire_->prune(start);
    wire_->busy.emplace_back(start, start + length);
    current_bits_ = bits;
    tx_timer_.start_after(length, [this] { finish_transmission(); });
  }

  void receive(const Frame& f) {
    if (!passes(options_.filters, f)) return;
    core_.deliver(f);
  }

  void deliver_to_others(const Frame& f) {
    for (VirtualBus* ep : wire_->endpoints) {
      if (ep == this && !options_.receive_own) continue;
      boost::asio::post(ep->ex_, [ep, alive = ep->alive_, f] {
        if (*alive) ep->receive(f);
      });
    }
  }

 private:
  void finish_transmission() {
    const Frame f = txq_.front();
    txq_.pop_front();
    ++core_.stats.tx_frames;
    core_.stats.tx_bits += current_bits_;
    wire_->transmitting = nullptr;
    deliver_to_others(f);
    // Frames already queued compete at once, as controllers waiting for bus idle do.
    wire_->arbitrate();
  }

  std::string uri_;
  boost::asio::any_io_executor ex_;
  Clock& clock_;
  BusOptions options_;
  std::shared_ptr<Wire> wire_;
  Timer tx_timer_;
  BusCore core_;
  std::deque<Frame> txq_;
  std::uint32_t current_bits_ = 0;
  bool closed_ = false;
  std::shared_ptr<bool> alive_ = std::make_shared<bool>(true);
};

void Wire::kick(const boost::asio::any_io_executor& ex) {
  if (transmitting != nullptr || arbitration_posted) return;
  arbitration_posted = true;
  // Deferred so that every frame queued in the same instant takes part in arbitration.
  boost::asio::post(ex, [self = weak_from_this()] {
    if (auto w = self.lock()) {
      w->arbitration_posted = false;
      w->arbitrate();
    }
  });
}

void Wire::arbitrate() {
  if (transmitting != nullptr) return;
  VirtualBus* winner = nullptr;
  for (VirtualBus* ep : endpoints) {
    if (!ep->has_pending()) continue;
    if (winner == nullptr || arbitration_key(ep->next()) < arbitration_key(winner->next())) winner = ep;
  }
  if (winner == nullptr) return;
  transmitting = winner;
  winner->start_transmission();
}

void Wire::remove(VirtualBus* ep) {
  std::erase(endpoints, ep);
  if (transmitting == ep) {
    // The sender went away mid-frame: the frame is lost and the wire is free again.
    transmitting = nullptr;
    for (VirtualBus* other : endpoints) {
      if (other->has_pending()) {
        kick(other->executor());
        break;
      }
    }
  }
}

double Wire::load(TimePoint now) {
  const TimePoint from = now - std::chrono::seconds(1);
  prune(now);
  Duration used{0};
  for (const auto& [start, end] : busy) {
    const TimePoint a = std::max(start, from);
    const TimePoint b = std::min(end, now);
    if (b > a) used += b - a;
  }
  return to_seconds(used);
}

}  // namespace

std::unique_ptr<Bus> open_virtual(std::string uri, std::string name, boost::asio::any_io_executor ex,
                                  Clock& clock, const BusOptions& options) {
  return std::make_unique<VirtualBus>(std::move(uri), std::move(name), std::move(ex), clock, options);
}

}  // namespace cellvisor::can::detail
