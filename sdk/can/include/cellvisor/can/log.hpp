// CAN traffic in candump's log format, "(1436509052.249713) vcan0 044#2A366C2BBA", one frame a
// line: written by any bus opened with BusOptions::log_file, read back and replayed onto a bus.
#pragma once

#include <boost/asio/any_io_executor.hpp>
#include <cellvisor/can/bus.hpp>
#include <cellvisor/clock.hpp>
#include <chrono>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

namespace cellvisor::can {

struct LogRecord {
  std::chrono::system_clock::time_point time;
  std::string interface;
  Frame frame;
};

std::string format_log_line(const LogRecord& record);
// Parses one line; a trailing direction token (candump -x writes " R" / " T") is ignored.
// Throws std::invalid_argument naming what is wrong.
LogRecord parse_log_line(std::string_view line);
// Reads a whole log, skipping blank lines; throws BusError "<file>:<line>: <reason>".
std::vector<LogRecord> read_log(const std::string& path);

// Sends logged frames onto a bus with their original spacing, through the clock (so a replay
// runs in virtual time too). Destroying the replay stops it.
class LogReplay {
 public:
  // Only records of `interface` are replayed, or all when it is empty.
  LogReplay(Bus& bus, std::vector<LogRecord> records, Clock& clock, boost::asio::any_io_executor ex,
            std::string interface = {});
  ~LogReplay();
  LogReplay(const LogReplay&) = delete;
  LogReplay& operator=(const LogReplay&) = delete;

  // Sends the first record now and the rest relative to it; done runs after the last one.
  void start(std::function<void()> done = {});
  std::size_t sent() const { return sent_; }
  bool finished() const { return next_ >= records_.size(); }

 private:
  void send_due();

  Bus& bus_;
  std::vector<LogRecord> records_;
  Clock& clock_;
  Timer timer_;
  std::size_t next_ = 0;
  std::size_t sent_ = 0;
  TimePoint start_{};
  std::function<void()> done_;
};

}  // namespace cellvisor::can
