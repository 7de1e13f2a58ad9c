// A Fast DDS participant for cellvisor's sensor topics, behind a small interface: writers and
// readers of Reading samples. A reader hands each sample to a handler on an Asio executor (the
// device's strand), never on Fast DDS's own threads.
#pragma once

#include <boost/asio/any_io_executor.hpp>
#include <cellvisor/dds/reading.hpp>

#include <chrono>
#include <cstddef>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>

namespace cellvisor::dds {

// Thrown when Fast DDS refuses: a participant, topic, writer or reader that cannot be created.
class DdsError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The QoS of one topic's writer or reader. The defaults are ROS 2's: reliable, volatile,
// keep the last 10. A reader and a writer match only if the writer offers what the reader asks.
struct TopicQos {
  bool reliable = true;
  bool transient_local = false;  // late-joining readers get the last `depth` samples
  int depth = 10;
};

struct ParticipantOptions {
  int domain = 0;  // 0 to 232
  std::string name = "cellvisor";
};

class ReadingWriter {
 public:
  virtual ~ReadingWriter() = default;
  // False if Fast DDS did not take the sample (history full, not enabled).
  virtual bool write(const Reading& r) = 0;
  // Readers matched now.
  virtual std::size_t matched() const = 0;
  // Waits (blocking the caller) until at least `n` readers match; false on timeout.
  virtual bool wait_for_readers(std::size_t n, std::chrono::milliseconds timeout) = 0;
  // Waits (blocking) until every matched reliable reader acknowledged what was written.
  virtual bool wait_for_acknowledgments(std::chrono::milliseconds timeout) = 0;
};

class ReadingReader {
 public:
  virtual ~ReadingReader() = default;
  virtual std::size_t matched() const = 0;
};

class Participant {
 public:
  explicit Participant(ParticipantOptions options = {});
  ~Participant();
  Participant(const Participant&) = delete;
  Participant& operator=(const Participant&) = delete;

  const ParticipantOptions& options() const;

  std::unique_ptr<ReadingWriter> writer(const std::string& topic, const TopicQos& qos = {});
  // `on_sample` runs on `executor`, in the order the samples arrived, until the reader is
  // destroyed (destroy it on that executor; nothing runs after).
  std::unique_ptr<ReadingReader> reader(const std::string& topic, boost::asio::any_io_executor executor,
                                        std::function<void(Reading)> on_sample, const TopicQos& qos = {});

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

// Checks a topic name as DDS takes it (non-empty, at most 255 characters, no white space);
// returns what is wrong, or an empty string.
std::string check_topic_name(const std::string& topic);

}  // namespace cellvisor::dds
