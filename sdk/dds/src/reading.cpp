#include <cellvisor/dds/reading.hpp>

#include <cstring>
#include <stdexcept>

namespace cellvisor::dds {

namespace {

constexpr std::size_t kSensorMax = 255, kQuantityMax = 63, kUnitMax = 31;

class Writer {
 public:
  Writer() { out_ = {0x00, 0x01, 0x00, 0x00}; }  // CDR_LE
  void align(std::size_t n) {
    while ((out_.size() - 4) % n) out_.push_back(0);
  }
  template <class T>
  void put(T v) {
    align(sizeof(T));
    std::uint8_t b[sizeof(T)];
    std::memcpy(b, &v, sizeof(T));  // little-endian host: x86-64, arm64
    out_.insert(out_.end(), b, b + sizeof(T));
  }
  void put_string(const std::string& s, std::size_t bound, const char* field) {
    if (s.size() > bound)
      throw std::invalid_argument(std::string("Reading.") + field + " is " + std::to_string(s.size()) +
                                  " bytes, over its bound of " + std::to_string(bound));
    if (s.find('\0') != std::string::npos)
      throw std::invalid_argument(std::string("Reading.") + field + " holds a NUL byte");
    put(std::uint32_t(s.size() + 1));
    out_.insert(out_.end(), s.begin(), s.end());
    out_.push_back(0);
  }
  std::vector<std::uint8_t> take() { return std::move(out_); }

 private:
  std::vector<std::uint8_t> out_;
};

class Reader {
 public:
  Reader(const std::uint8_t* d, std::size_t n, bool big) : d_(d), n_(n), big_(big) {}
  bool align(std::size_t k) {
    while ((pos_ - 4) % k) {
      if (pos_ >= n_) return false;
      ++pos_;
    }
    return true;
  }
  template <class T>
  bool get(T& v) {
    if (!align(sizeof(T)) || n_ - pos_ < sizeof(T)) return false;
    std::uint8_t b[sizeof(T)];
    std::memcpy(b, d_ + pos_, sizeof(T));
    if (big_)
      for (std::size_t i = 0; i < sizeof(T) / 2; ++i) std::swap(b[i], b[sizeof(T) - 1 - i]);
    std::memcpy(&v, b, sizeof(T));
    pos_ += sizeof(T);
    return true;
  }
  bool get_string(std::string& s, std::size_t bound) {
    std::uint32_t len = 0;
    if (!get(len) || len == 0 || len - 1 > bound || n_ - pos_ < len) return false;
    if (d_[pos_ + len - 1] != 0) return false;
    s.assign(reinterpret_cast<const char*>(d_ + pos_), len - 1);
    if (s.find('\0') != std::string::npos) return false;
    pos_ += len;
    return true;
  }
  void skip_header() { pos_ = 4; }

 private:
  const std::uint8_t* d_;
  std::size_t n_, pos_ = 0;
  bool big_;
};

}  // namespace

namespace {

// The encoded size for strings of these lengths: the header, three strings (length, bytes, NUL)
// each aligned on 4, padding to 8 before the double, the int64 and the uint32.
std::uint32_t size_for(std::size_t sensor, std::size_t quantity, std::size_t unit) {
  std::size_t n = 0;
  for (std::size_t len : {sensor, quantity, unit}) n = (n + 3) / 4 * 4 + 4 + len + 1;
  n = (n + 7) / 8 * 8 + 8 + 8 + 4;
  return std::uint32_t(4 + n);
}

}  // namespace

std::uint32_t reading_max_size() { return size_for(kSensorMax, kQuantityMax, kUnitMax); }

std::uint32_t encoded_size(const Reading& r) { return size_for(r.sensor.size(), r.quantity.size(), r.unit.size()); }

std::vector<std::uint8_t> encode(const Reading& r) {
  Writer w;
  w.put_string(r.sensor, kSensorMax, "sensor");
  w.put_string(r.quantity, kQuantityMax, "quantity");
  w.put_string(r.unit, kUnitMax, "unit");
  w.put(r.value);
  w.put(r.stamp_ns);
  w.put(r.sequence);
  return w.take();
}

std::optional<Reading> decode(const std::uint8_t* data, std::size_t size) {
  if (size < 4 || data[0] != 0x00 || (data[1] != 0x00 && data[1] != 0x01)) return std::nullopt;
  Reader rd(data, size, data[1] == 0x00);
  rd.skip_header();
  Reading r;
  if (!rd.get_string(r.sensor, kSensorMax) || !rd.get_string(r.quantity, kQuantityMax) ||
      !rd.get_string(r.unit, kUnitMax) || !rd.get(r.value) || !rd.get(r.stamp_ns) || !rd.get(r.sequence))
    return std::nullopt;
  return r;
}

}  // namespace cellvisor::dds
