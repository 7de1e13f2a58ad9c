#include <cellvisor/can/log.hpp>
#include <cstdio>
#include <fstream>
#include <map>
#include <mutex>

#include "backends.hpp"

namespace cellvisor::can {

std::string format_log_line(const LogRecord& r) {
  using namespace std::chrono;
  const auto us = duration_cast<microseconds>(r.time.time_since_epoch()).count();
  char stamp[48];
  std::snprintf(stamp, sizeof stamp, "(%lld.%06lld) ", static_cast<long long>(us / 1'000'000),
                static_cast<long long>(us % 1'000'000));
  return stamp + r.interface + ' ' + to_string(r.frame);
}

LogRecord parse_log_line(std::string_view line) {
  auto fail = [&](const std::string& why) -> LogRecord {
    throw std::invalid_argument("CAN log line \"" + std::string(line.substr(0, 100)) + "\": " + why);
  };
  while (!line.empty() && (line.back() == '\r' || line.back() == '\n' || line.back() == ' ')) line.remove_suffix(1);
  if (line.empty() || line.front() != '(') return fail("does not start with \"(seconds.microseconds)\"");
  const auto close = line.find(')');
  if (close == std::string_view::npos) return fail("no ')' after the time stamp");
  const auto stamp = line.substr(1, close - 1);
  const auto dot = stamp.find('.');
  if (dot == std::string_view::npos || dot == 0 || stamp.size() - dot - 1 != 6)
    return fail("time stamp is not seconds.microseconds with 6 digits");
  long long sec = 0;
  long long usec = 0;
  for (std::size_t i = 0; i < stamp.size(); ++i) {
    if (i == dot) continue;
    const char c = stamp[i];
    if (c < '0' || c > '9') return fail(std::string("'") + c + "' in the time stamp");
    if (i < dot) {
      sec = sec * 10 + (c - '0');
      // system_clock counts nanoseconds in 64 bits: about 292 years either side of 1970.
      if (sec > 9'000'000'000LL) return fail("time stamp beyond the year 2255");
    } else {
      usec = usec * 10 + (c - '0');
    }
  }
  auto rest = line.substr(close + 1);
  if (rest.empty() || rest.front() != ' ') return fail("no interface after the time stamp");
  rest.remove_prefix(1);
  const auto sp = rest.find(' ');
  if (sp == 0 || sp == std::string_view::npos) return fail("no frame after the interface");
  LogRecord r;
  r.interface = std::string(rest.substr(0, sp));
  auto frame_text = rest.substr(sp + 1);
  if (const auto dir = frame_text.find(' '); dir != std::string_view::npos) frame_text = frame_text.substr(0, dir);
  r.frame = parse_frame(frame_text);
  r.time = std::chrono::system_clock::time_point(std::chrono::duration_cast<std::chrono::system_clock::duration>(
      std::chrono::seconds(sec) + std::chrono::microseconds(usec)));
  return r;
}

std::vector<LogRecord> read_log(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw BusError(path + ": cannot open CAN log");
  std::vector<LogRecord> out;
  std::string line;
  std::size_t n = 0;
  while (std::getline(in, line)) {
    ++n;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    try {
      out.push_back(parse_log_line(line));
    } catch (const std::invalid_argument& e) {
      throw BusError(path + ":" + std::to_string(n) + ": " + e.what());
    }
  }
  return out;
}

LogReplay::LogReplay(Bus& bus, std::vector<LogRecord> records, Clock& clock, boost::asio::any_io_executor ex,
                     std::string interface)
    : bus_(bus), clock_(clock), timer_(clock, std::move(ex)) {
  for (auto& r : records)
    if (interface.empty() || r.interface == interface) records_.push_back(std::move(r));
}

LogReplay::~LogReplay() { timer_.cancel(); }

void LogReplay::start(std::function<void()> done) {
  done_ = std::move(done);
  next_ = 0;
  sent_ = 0;
  start_ = clock_.now();
  send_due();
}

void LogReplay::send_due() {
  if (records_.empty()) {
    if (done_) done_();
    return;
  }
  const auto first = records_.front().time;
  while (next_ < records_.size()) {
    const auto due = start_ + std::chrono::duration_cast<Duration>(records_[next_].time - first);
    if (due > clock_.now()) {
      timer_.start_at(due, [this] { send_due(); });
      return;
    }
    bus_.send(records_[next_].frame);
    ++next_;
    ++sent_;
  }
  if (done_) done_();
}

namespace detail {
namespace {

// One writer per file in the process, so several buses logging to one file interleave whole
// lines instead of truncating each other.
class LogWriter {
 public:
  explicit LogWriter(const std::string& path) : path_(path), out_(path, std::ios::out | std::ios::trunc) {
    if (!out_) throw BusError(path + ": cannot open CAN log for writing");
  }
  void write(const LogRecord& r) {
    out_ << format_log_line(r) << '\n';
    out_.flush();  // a log is read most when the process died
  }

 private:
  std::string path_;
  std::ofstream out_;
};

std::shared_ptr<LogWriter> writer_for(const std::string& path) {
  static std::mutex m;
  static std::map<std::string, std::weak_ptr<LogWriter>> writers;
  std::lock_guard lock(m);
  if (auto it = writers.find(path); it != writers.end())
    if (auto w = it->second.lock()) return w;
  auto w = std::make_shared<LogWriter>(path);
  writers[path] = w;
  return w;
}

class LoggedBus final : public Bus {
 public:
  LoggedBus(std::unique_ptr<Bus> inner, std::string iface, Clock& clock, const std::string& path)
      : inner_(std::move(inner)), iface_(std::move(iface)), clock_(clock), writer_(writer_for(path)) {
    inner_->on_receive([this](const Frame& f) { log(f); });
  }
  ~LoggedBus() override { inner_->close(); }
  const std::string& uri() const override { return inner_->uri(); }
  void send(const Frame& frame) override {
    inner_->send(frame);
    log(frame);
  }
  void on_receive(ReceiveHandler handler) override { inner_->on_receive(std::move(handler)); }
  void on_state(StateHandler handler) override { inner_->on_state(std::move(handler)); }
  BusState state() const override { return inner_->state(); }
  std::string state_detail() const override { return inner_->state_detail(); }
  BusStatistics statistics() const override { return inner_->statistics(); }
  void close() override { inner_->close(); }

 private:
  void log(const Frame& f) { writer_->write(LogRecord{clock_.to_system(clock_.now()), iface_, f}); }

  std::unique_ptr<Bus> inner_;
  std::string iface_;
  Clock& clock_;
  std::shared_ptr<LogWriter> writer_;
};

}  // namespace

std::unique_ptr<Bus> with_log(std::unique_ptr<Bus> bus, std::string iface, Clock& clock, const std::string& path) {
  return std::make_unique<LoggedBus>(std::move(bus), std::move(iface), clock, path);
}

}  // namespace detail
}  // namespace cellvisor::can
