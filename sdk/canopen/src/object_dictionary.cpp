#include <cellvisor/canopen/object_dictionary.hpp>
#include <cellvisor/canopen/protocol.hpp>

#include <algorithm>
#include <stdexcept>

namespace cellvisor::canopen {

std::size_t size_of(DataType t) {
  switch (t) {
    case DataType::boolean: case DataType::i8: case DataType::u8: return 1;
    case DataType::i16: case DataType::u16: return 2;
    case DataType::i32: case DataType::u32: return 4;
    case DataType::i64: case DataType::u64: return 8;
    case DataType::visible_string: case DataType::domain: return 0;
  }
  return 0;
}

bool is_signed(DataType t) {
  return t == DataType::i8 || t == DataType::i16 || t == DataType::i32 || t == DataType::i64;
}

const char* to_string(DataType t) {
  switch (t) {
    case DataType::boolean: return "bool";
    case DataType::i8: return "i8";
    case DataType::i16: return "i16";
    case DataType::i32: return "i32";
    case DataType::u8: return "u8";
    case DataType::u16: return "u16";
    case DataType::u32: return "u32";
    case DataType::visible_string: return "string";
    case DataType::domain: return "domain";
    case DataType::i64: return "i64";
    case DataType::u64: return "u64";
  }
  return "?";
}

std::uint64_t ObjectEntry::raw() const { return from_le(value); }
std::int64_t ObjectEntry::as_signed() const {
  const std::uint64_t r = raw();
  return is_signed(type) ? sign_extend(r, unsigned(size_of(type) * 8)) : std::int64_t(r);
}

ObjectEntry& ObjectDictionary::add(std::uint16_t index, std::uint8_t sub, std::string name, DataType type,
                                   Access access, std::uint64_t initial, bool pdo_mappable) {
  ObjectEntry e;
  e.index = index;
  e.sub = sub;
  e.name = std::move(name);
  e.type = type;
  e.access = access;
  e.pdo_mappable = pdo_mappable;
  e.value = le_bytes(initial, size_of(type));
  auto [it, inserted] = entries_.insert_or_assign(key(index, sub), std::move(e));
  (void)inserted;
  return it->second;
}

ObjectEntry& ObjectDictionary::add_string(std::uint16_t index, std::uint8_t sub, std::string name,
                                          Access access, const std::string& initial) {
  auto& e = add(index, sub, std::move(name), DataType::visible_string, access);
  e.value.assign(initial.begin(), initial.end());
  return e;
}

void ObjectDictionary::remove_range(std::uint16_t first, std::uint16_t last) {
  entries_.erase(entries_.lower_bound(key(first, 0)), entries_.upper_bound(key(last, 0xFF)));
}

ObjectEntry* ObjectDictionary::find(std::uint16_t index, std::uint8_t sub) {
  auto it = entries_.find(key(index, sub));
  return it == entries_.end() ? nullptr : &it->second;
}
const ObjectEntry* ObjectDictionary::find(std::uint16_t index, std::uint8_t sub) const {
  auto it = entries_.find(key(index, sub));
  return it == entries_.end() ? nullptr : &it->second;
}

bool ObjectDictionary::has_index(std::uint16_t index) const {
  auto it = entries_.lower_bound(key(index, 0));
  return it != entries_.end() && (it->first >> 8) == index;
}

std::uint32_t ObjectDictionary::read(std::uint16_t index, std::uint8_t sub, std::vector<std::uint8_t>& out) {
  auto* e = find(index, sub);
  if (!e) return has_index(index) ? abort_code::no_subindex : abort_code::no_object;
  if (e->access == Access::wo) return abort_code::write_only;
  if (e->refresh) e->refresh();
  out = e->value;
  return 0;
}

std::uint32_t ObjectDictionary::check_writable(std::uint16_t index, std::uint8_t sub) const {
  const auto* e = find(index, sub);
  if (!e) return has_index(index) ? abort_code::no_subindex : abort_code::no_object;
  if (e->access == Access::ro || e->access == Access::const_) return abort_code::read_only;
  return 0;
}

std::uint32_t ObjectDictionary::write(std::uint16_t index, std::uint8_t sub, std::span<const std::uint8_t> data) {
  if (auto code = check_writable(index, sub)) return code;
  auto* e = find(index, sub);
  const std::size_t size = size_of(e->type);
  if (size != 0 && data.size() != size) return abort_code::length_mismatch;
  if (size != 0 && (e->min || e->max)) {
    const std::uint64_t raw = from_le(data);
    const std::int64_t v = is_signed(e->type) ? sign_extend(raw, unsigned(size * 8)) : std::int64_t(raw);
    if (e->max && v > *e->max) return abort_code::value_too_high;
    if (e->min && v < *e->min) return abort_code::value_too_low;
  }
  if (e->validate)
    if (auto code = e->validate(data)) return code;
  e->value.assign(data.begin(), data.end());
  if (e->changed) e->changed();
  return 0;
}

void ObjectDictionary::set(std::uint16_t index, std::uint8_t sub, std::uint64_t raw, bool notify) {
  auto* e = find(index, sub);
  if (!e) throw std::out_of_range("object dictionary has no entry " + std::to_string(index) + ":" + std::to_string(sub));
  e->value = le_bytes(raw, size_of(e->type));
  if (notify && e->changed) e->changed();
}

std::uint64_t ObjectDictionary::get(std::uint16_t index, std::uint8_t sub) const {
  const auto* e = find(index, sub);
  if (!e) throw std::out_of_range("object dictionary has no entry " + std::to_string(index) + ":" + std::to_string(sub));
  return e->raw();
}

std::int64_t ObjectDictionary::get_signed(std::uint16_t index, std::uint8_t sub) const {
  const auto* e = find(index, sub);
  if (!e) throw std::out_of_range("object dictionary has no entry " + std::to_string(index) + ":" + std::to_string(sub));
  return e->as_signed();
}

// ---- SdoServer ----

std::array<std::uint8_t, 8> SdoServer::abort(std::uint16_t index, std::uint8_t sub, std::uint32_t code) {
  state_ = State::idle;
  buffer_.clear();
  return sdo_abort(index, sub, code);
}

void SdoServer::reset() {
  state_ = State::idle;
  buffer_.clear();
  offset_ = 0;
  toggle_ = false;
  expected_.reset();
}

std::optional<std::array<std::uint8_t, 8>> SdoServer::timeout() {
  if (state_ == State::idle) return std::nullopt;
  return abort(index_, sub_, abort_code::timeout);
}

std::optional<std::array<std::uint8_t, 8>> SdoServer::handle(std::span<const std::uint8_t> r) {
  if (r.size() < 8) {
    const std::uint16_t idx = r.size() >= 3 ? std::uint16_t(r[1] | r[2] << 8) : 0;
    const std::uint8_t sub = r.size() >= 4 ? r[3] : 0;
    return abort(idx, sub, abort_code::bad_command);
  }
  const std::uint8_t cmd = r[0];
  const std::uint8_t ccs = cmd >> 5;
  const std::uint16_t index = std::uint16_t(r[1] | r[2] << 8);
  const std::uint8_t sub = r[3];
  SdoPayload out{};

  if (ccs == 4) {  // client abort: nothing to answer
    reset();
    return std::nullopt;
  }
  if (ccs == 1) {  // initiate download
    reset();
    const bool expedited = cmd & 0x02;
    const bool sized = cmd & 0x01;
    if (auto code = od_->check_writable(index, sub)) return abort(index, sub, code);
    if (expedited) {
      const std::size_t n = sized ? 4 - ((cmd >> 2) & 0x03) : 4;
      if (auto code = od_->write(index, sub, r.subspan(4, n))) return abort(index, sub, code);
      out[0] = 0x60;
      out[1] = r[1]; out[2] = r[2]; out[3] = sub;
      return out;
    }
    state_ = State::downloading;
    index_ = index;
    sub_ = sub;
    if (sized) {
      expected_ = std::size_t(from_le(r.subspan(4, 4)));
      const auto* e = od_->find(index, sub);
      const std::size_t size = size_of(e->type);
      if (size != 0 && *expected_ != size) return abort(index, sub, abort_code::length_mismatch);
      if (*expected_ > 4096) return abort(index, sub, abort_code::out_of_memory);
    }
    out[0] = 0x60;
    out[1] = r[1]; out[2] = r[2]; out[3] = sub;
    return out;
  }
  if (ccs == 0) {  // download segment
    if (state_ != State::downloading) return abort(index_, sub_, abort_code::bad_command);
    const bool t = cmd & 0x10;
    if (t != toggle_) return abort(index_, sub_, abort_code::toggle);
    const std::size_t n = 7 - ((cmd >> 1) & 0x07);
    buffer_.insert(buffer_.end(), r.begin() + 1, r.begin() + 1 + std::ptrdiff_t(n));
    if (buffer_.size() > 4096 || (expected_ && buffer_.size() > *expected_))
      return abort(index_, sub_, abort_code::too_long);
    out[0] = std::uint8_t(0x20 | (t ? 0x10 : 0));
    if (cmd & 0x01) {
      if (expected_ && buffer_.size() != *expected_) return abort(index_, sub_, abort_code::too_short);
      const auto data = std::move(buffer_);
      const auto idx = index_;
      const auto s = sub_;
      reset();
      if (auto code = od_->write(idx, s, data)) return abort(idx, s, code);
      return out;
    }
    toggle_ = !toggle_;
    return out;
  }
  if (ccs == 2) {  // initiate upload
    reset();
    std::vector<std::uint8_t> value;
    if (auto code = od_->read(index, sub, value)) return abort(index, sub, code);
    out[1] = r[1]; out[2] = r[2]; out[3] = sub;
    if (!value.empty() && value.size() <= 4) {
      out[0] = std::uint8_t(0x43 | ((4 - value.size()) << 2));
      std::copy(value.begin(), value.end(), out.begin() + 4);
      return out;
    }
    out[0] = 0x41;
    for (int i = 0; i < 4; ++i) out[4 + std::size_t(i)] = std::uint8_t(value.size() >> (8 * i));
    state_ = State::uploading;
    index_ = index;
    sub_ = sub;
    buffer_ = std::move(value);
    return out;
  }
  if (ccs == 3) {  // upload segment
    if (state_ != State::uploading) return abort(index, sub, abort_code::bad_command);
    const bool t = cmd & 0x10;
    if (t != toggle_) return abort(index_, sub_, abort_code::toggle);
    const std::size_t n = std::min<std::size_t>(7, buffer_.size() - offset_);
    const bool last = offset_ + n >= buffer_.size();
    out[0] = std::uint8_t((t ? 0x10 : 0) | ((7 - n) << 1) | (last ? 1 : 0));
    std::copy(buffer_.begin() + std::ptrdiff_t(offset_), buffer_.begin() + std::ptrdiff_t(offset_ + n), out.begin() + 1);
    offset_ += n;
    toggle_ = !toggle_;
    if (last) reset();
    return out;
  }
  return abort(index, sub, abort_code::bad_command);
}

}  // namespace cellvisor::canopen
