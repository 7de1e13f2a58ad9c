#include <cellvisor/canopen/eds.hpp>

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <memory>
#include <sstream>

namespace cellvisor::canopen {

EdsError::EdsError(const std::string& file, int line, const std::string& what)
    : std::runtime_error(file + (line > 0 ? ":" + std::to_string(line) : std::string()) + ": " + what),
      file_(file),
      line_(line) {}

namespace {

using Kind = EdsDataType::Kind;

constexpr std::array<EdsDataType, 25> data_types{{
    {0x01, "BOOLEAN", Kind::boolean, 1, false},
    {0x02, "INTEGER8", Kind::integer, 1, true},
    {0x03, "INTEGER16", Kind::integer, 2, true},
    {0x04, "INTEGER32", Kind::integer, 4, true},
    {0x05, "UNSIGNED8", Kind::integer, 1, false},
    {0x06, "UNSIGNED16", Kind::integer, 2, false},
    {0x07, "UNSIGNED32", Kind::integer, 4, false},
    {0x08, "REAL32", Kind::real, 4, true},
    {0x09, "VISIBLE_STRING", Kind::visible_string, 0, false},
    {0x0A, "OCTET_STRING", Kind::octet_string, 0, false},
    {0x0B, "UNICODE_STRING", Kind::unicode_string, 0, false},
    {0x0C, "TIME_OF_DAY", Kind::time, 6, false},
    {0x0D, "TIME_DIFFERENCE", Kind::time, 6, false},
    {0x0F, "DOMAIN", Kind::domain, 0, false},
    {0x10, "INTEGER24", Kind::integer, 3, true},
    {0x11, "REAL64", Kind::real, 8, true},
    {0x12, "INTEGER40", Kind::integer, 5, true},
    {0x13, "INTEGER48", Kind::integer, 6, true},
    {0x14, "INTEGER56", Kind::integer, 7, true},
    {0x15, "INTEGER64", Kind::integer, 8, true},
    {0x16, "UNSIGNED24", Kind::integer, 3, false},
    {0x18, "UNSIGNED40", Kind::integer, 5, false},
    {0x19, "UNSIGNED48", Kind::integer, 6, false},
    {0x1A, "UNSIGNED56", Kind::integer, 7, false},
    {0x1B, "UNSIGNED64", Kind::integer, 8, false},
}};

std::string lower(std::string_view s) {
  std::string out(s);
  for (auto& c : out) c = char(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.front()))) s.remove_prefix(1);
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.back()))) s.remove_suffix(1);
  return s;
}

bool is_hex(std::string_view s) {
  return !s.empty() && std::all_of(s.begin(), s.end(), [](char c) { return std::isxdigit(static_cast<unsigned char>(c)); });
}

std::string hex4(unsigned v) {
  char b[8];
  std::snprintf(b, sizeof b, "%04X", v & 0xFFFF);
  return b;
}

std::string entry_label(const EdsEntry& e) { return object_name(e.index, e.sub) + " " + e.name; }

// ---- the INI layer ----
struct Key {
  std::string name;  // as written
  std::string value;
  int line = 0;
};
struct Section {
  std::string name;  // as written
  int line = 0;
  std::map<std::string, Key> keys;  // by lower-case name
  bool used = false;

  const Key* get(std::string_view key) const {
    auto it = keys.find(lower(key));
    return it == keys.end() ? nullptr : &it->second;
  }
};

class Reader {
 public:
  Reader(std::string_view text, std::string file) : file_(std::move(file)) { split(text); }

  [[noreturn]] void fail(int line, const std::string& what) const { throw EdsError(file_, line, what); }

  Section* section(std::string_view name) {
    auto it = sections_.find(lower(name));
    if (it == sections_.end()) return nullptr;
    it->second.used = true;
    return &it->second;
  }
  std::map<std::string, Section>& all() { return sections_; }

  // A key's value as an integer in [min, max].
  std::int64_t integer(const Section& s, const Key& k, std::int64_t min, std::int64_t max) const {
    std::int64_t v = 0;
    try {
      v = eval_integer(k.value, 0);
    } catch (const std::invalid_argument& e) {
      fail(k.line, "[" + s.name + "] " + k.name + ": " + e.what());
    }
    if (v < min || v > max)
      fail(k.line, "[" + s.name + "] " + k.name + ": " + k.value + " is outside " + std::to_string(min) + ".." +
                       std::to_string(max));
    return v;
  }
  std::optional<std::int64_t> integer(const Section& s, std::string_view key, std::int64_t min,
                                      std::int64_t max) const {
    const Key* k = s.get(key);
    if (!k) return std::nullopt;
    return integer(s, *k, min, max);
  }
  const Key& required(const Section& s, std::string_view key) const {
    const Key* k = s.get(key);
    if (!k) fail(s.line, "[" + s.name + "] has no " + std::string(key));
    return *k;
  }

 private:
  void split(std::string_view text) {
    if (text.substr(0, 3) == "\xEF\xBB\xBF") text.remove_prefix(3);
    Section* current = nullptr;
    int number = 0;
    while (!text.empty()) {
      const auto nl = text.find('\n');
      std::string_view raw = text.substr(0, nl);
      text = nl == std::string_view::npos ? std::string_view{} : text.substr(nl + 1);
      ++number;
      const auto line = trim(raw);
      if (line.empty() || line.front() == ';') continue;
      if (line.front() == '[') {
        if (line.back() != ']') fail(number, "a section header must end with ']'");
        const auto name = trim(line.substr(1, line.size() - 2));
        if (name.empty()) fail(number, "empty section name");
        auto [it, inserted] = sections_.try_emplace(lower(name));
        if (!inserted) fail(number, "section [" + std::string(name) + "] again (first at line " +
                                        std::to_string(it->second.line) + ")");
        it->second.name = std::string(name);
        it->second.line = number;
        current = &it->second;
        continue;
      }
      const auto eq = line.find('=');
      if (eq == std::string_view::npos) fail(number, "expected [section] or key=value, not \"" + std::string(line) + "\"");
      const auto key = trim(line.substr(0, eq));
      if (key.empty()) fail(number, "a key is missing before '='");
      if (!current) fail(number, "key " + std::string(key) + " before the first [section]");
      auto [it, inserted] = current->keys.try_emplace(lower(key));
      if (!inserted)
        fail(number, "[" + current->name + "] " + std::string(key) + " again (first at line " +
                         std::to_string(it->second.line) + ")");
      it->second = Key{std::string(key), std::string(trim(line.substr(eq + 1))), number};
    }
  }

  std::string file_;
  std::map<std::string, Section> sections_;
};

// "1018" -> 0x1018; "1018sub2" -> (0x1018, 2); nothing for other names.
struct ObjectSectionName {
  std::uint16_t index = 0;
  std::optional<std::uint8_t> sub;
  bool compact = false;  // 1018Name / 1018Value (CompactSubObj)
};
std::optional<ObjectSectionName> object_section_name(std::string_view name) {
  if (name.size() < 4 || !is_hex(name.substr(0, 4))) return std::nullopt;
  ObjectSectionName n;
  n.index = std::uint16_t(std::stoul(std::string(name.substr(0, 4)), nullptr, 16));
  const auto rest = lower(name.substr(4));
  if (rest.empty()) return n;
  if (rest.size() > 3 && rest.size() <= 5 && rest.substr(0, 3) == "sub" && is_hex(rest.substr(3))) {
    n.sub = std::uint8_t(std::stoul(rest.substr(3), nullptr, 16));
    return n;
  }
  if (rest == "name" || rest == "value") {
    n.compact = true;
    return n;
  }
  return std::nullopt;
}

void read_value_keys(Reader& r, const Section& s, EdsEntry& e) {
  e.name = r.required(s, "ParameterName").value;
  const Key& dt = r.required(s, "DataType");
  e.data_type = std::uint16_t(r.integer(s, dt, 0, 0xFFFF));
  if (!eds_data_type(e.data_type))
    r.fail(dt.line, "[" + s.name + "] DataType: unknown data type 0x" + hex4(e.data_type));
  const Key& at = r.required(s, "AccessType");
  e.access_type = lower(at.value);
  static const char* const accesses[] = {"ro", "wo", "rw", "rwr", "rww", "const"};
  if (std::none_of(std::begin(accesses), std::end(accesses), [&](const char* a) { return e.access_type == a; }))
    r.fail(at.line, "[" + s.name + "] AccessType: \"" + at.value + "\" is not ro, wo, rw, rwr, rww or const");
  if (const Key* k = s.get("DefaultValue")) {
    e.default_value = k->value;
    e.default_line = k->line;
  }
  if (const Key* k = s.get("LowLimit"); k && !k->value.empty()) {
    e.low_limit = k->value;
    e.low_line = k->line;
  }
  if (const Key* k = s.get("HighLimit"); k && !k->value.empty()) {
    e.high_limit = k->value;
    e.high_line = k->line;
  }
  if (const Key* k = s.get("ParameterValue")) {
    e.parameter_value = k->value;
    e.parameter_line = k->line;
  }
  if (const Key* k = s.get("Denotation")) e.denotation = k->value;
  if (auto m = r.integer(s, "PDOMapping", 0, 1)) e.pdo_mapping = *m == 1;
  e.line = s.line;
}

bool uses_node_id(const std::string& text) { return lower(text).find("$nodeid") != std::string::npos; }

// Checks what can be checked before a node id is known: a value without $NODEID is encoded in
// full; one with $NODEID is evaluated for node 1 to check its form.
void check_values(const Eds& eds, const EdsEntry& e) {
  auto check = [&](const std::string& text, int line) {
    if (text.empty() && e.type().size != 0) return;  // no value given
    encode_value(eds, e, text, line, uses_node_id(text) ? NodeId(1) : NodeId(0));
  };
  check(e.default_value, e.default_line ? e.default_line : e.line);
  if (e.parameter_value) check(*e.parameter_value, e.parameter_line);
}

double eval_real(std::string_view text) {
  const std::string s(trim(text));
  std::size_t used = 0;
  double v = 0;
  try {
    v = std::stod(s, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (s.empty() || used != s.size()) throw std::invalid_argument("\"" + s + "\" is not a number");
  return v;
}

}  // namespace

const EdsDataType* eds_data_type(std::uint16_t code) {
  for (const auto& t : data_types)
    if (t.code == code) return &t;
  return nullptr;
}

const EdsDataType& EdsEntry::type() const {
  const auto* t = eds_data_type(data_type);
  if (!t) throw std::logic_error("EDS entry " + object_name(index, sub) + " has an unchecked data type");
  return *t;
}

Access EdsEntry::access() const {
  if (access_type == "ro") return Access::ro;
  if (access_type == "wo") return Access::wo;
  if (access_type == "const") return Access::const_;
  return Access::rw;
}
bool EdsEntry::readable() const { return access_type != "wo"; }
bool EdsEntry::writable() const { return access_type != "ro" && access_type != "const"; }

const EdsObject* Eds::object(std::uint16_t index) const {
  auto it = objects.find(index);
  return it == objects.end() ? nullptr : &it->second;
}
const EdsEntry* Eds::find(std::uint16_t index, std::uint8_t sub) const {
  const auto* o = object(index);
  if (!o) return nullptr;
  auto it = o->entries.find(sub);
  return it == o->entries.end() ? nullptr : &it->second;
}
std::string Eds::where(int line) const { return line > 0 ? file + ":" + std::to_string(line) : file; }

std::int64_t eval_integer(std::string_view text, NodeId node) {
  const std::string whole(trim(text));
  if (whole.empty()) throw std::invalid_argument("no value");
  std::int64_t sum = 0;
  std::size_t i = 0;
  bool first = true;
  while (i < whole.size()) {
    int sign = 1;
    if (whole[i] == '+' || whole[i] == '-') {
      sign = whole[i] == '-' ? -1 : 1;
      ++i;
    } else if (!first) {
      throw std::invalid_argument("\"" + whole + "\": expected + or - before \"" + whole.substr(i) + "\"");
    }
    while (i < whole.size() && whole[i] == ' ') ++i;
    std::size_t end = i;
    while (end < whole.size() && whole[end] != '+' && whole[end] != '-' && whole[end] != ' ') ++end;
    const std::string term = whole.substr(i, end - i);
    if (term.empty()) throw std::invalid_argument("\"" + whole + "\": a term is missing");
    std::int64_t value = 0;
    if (lower(term) == "$nodeid") {
      if (node == 0) throw std::invalid_argument("\"" + whole + "\" uses $NODEID but no node id is known");
      value = node;
    } else {
      int base = 10;
      std::string digits = term;
      if (digits.size() >= 2 && digits[0] == '0' && (digits[1] == 'x' || digits[1] == 'X')) {
        base = 16;
        digits = digits.substr(2);
        if (digits.empty()) throw std::invalid_argument("\"" + whole + "\": \"" + term + "\" is not a hexadecimal number");
      } else if (digits.size() > 1 && digits[0] == '0') {
        base = 8;  // CiA 306: a leading 0 means octal
        digits = digits.substr(1);
      }
      std::uint64_t u = 0;
      for (char c : digits) {
        int d = -1;
        if (c >= '0' && c <= '9') d = c - '0';
        else if (base == 16 && std::isxdigit(static_cast<unsigned char>(c)))
          d = std::tolower(static_cast<unsigned char>(c)) - 'a' + 10;
        if (d < 0 || d >= base)
          throw std::invalid_argument("\"" + whole + "\": \"" + term + "\" is not a " +
                                      (base == 16 ? "hexadecimal" : base == 8 ? "octal" : "decimal") + " number");
        if (u > (std::uint64_t(std::numeric_limits<std::int64_t>::max()) - std::uint64_t(d)) / std::uint64_t(base))
          throw std::invalid_argument("\"" + whole + "\" is too large");
        u = u * std::uint64_t(base) + std::uint64_t(d);
      }
      value = std::int64_t(u);
    }
    if (__builtin_add_overflow(sum, sign * value, &sum)) throw std::invalid_argument("\"" + whole + "\" is too large");
    while (end < whole.size() && whole[end] == ' ') ++end;
    i = end;
    first = false;
  }
  return sum;
}

std::vector<std::uint8_t> encode_value(const Eds& eds, const EdsEntry& e, const std::string& text, int line,
                                       NodeId node) {
  const auto& t = e.type();
  auto fail = [&](const std::string& what) -> EdsError {
    return EdsError(eds.file, line, entry_label(e) + ": " + what);
  };
  switch (t.kind) {
    case Kind::visible_string:
      return {text.begin(), text.end()};
    case Kind::octet_string:
    case Kind::unicode_string:
    case Kind::domain: {
      std::string digits;
      for (char c : text)
        if (c != ' ') digits += c;
      if (digits.size() > 2 && digits[0] == '0' && (digits[1] == 'x' || digits[1] == 'X')) digits = digits.substr(2);
      if (!digits.empty() && (!is_hex(digits) || digits.size() % 2))
        throw fail("\"" + text + "\" is not an even number of hexadecimal digits (" + t.name + ")");
      std::vector<std::uint8_t> out;
      for (std::size_t i = 0; i < digits.size(); i += 2) out.push_back(std::uint8_t(std::stoul(digits.substr(i, 2), nullptr, 16)));
      return out;
    }
    case Kind::real: {
      double v = 0, lo = -INFINITY, hi = INFINITY;
      try {
        v = eval_real(text);
        if (e.low_limit) lo = eval_real(*e.low_limit);
        if (e.high_limit) hi = eval_real(*e.high_limit);
      } catch (const std::invalid_argument& x) {
        throw fail(x.what());
      }
      if (v < lo) throw fail(text + " is below LowLimit " + *e.low_limit);
      if (v > hi) throw fail(text + " is above HighLimit " + *e.high_limit);
      if (t.size == 4) {
        const float f = float(v);
        std::uint32_t bits = 0;
        std::memcpy(&bits, &f, sizeof bits);
        return le_bytes(bits, 4);
      }
      std::uint64_t bits = 0;
      std::memcpy(&bits, &v, sizeof bits);
      return le_bytes(bits, 8);
    }
    case Kind::boolean:
    case Kind::integer:
    case Kind::time: {
      std::int64_t v = 0;
      std::optional<std::int64_t> lo, hi;
      try {
        v = eval_integer(text, node);
        if (e.low_limit) lo = eval_integer(*e.low_limit, node ? node : 1);
        if (e.high_limit) hi = eval_integer(*e.high_limit, node ? node : 1);
      } catch (const std::invalid_argument& x) {
        throw fail(x.what());
      }
      const unsigned bits = unsigned(t.size * 8);
      std::int64_t min = 0, max = 0;
      if (t.kind == Kind::boolean) {
        max = 1;
      } else if (t.is_signed) {
        min = bits == 64 ? std::numeric_limits<std::int64_t>::min() : -(std::int64_t(1) << (bits - 1));
        max = bits == 64 ? std::numeric_limits<std::int64_t>::max() : (std::int64_t(1) << (bits - 1)) - 1;
      } else {
        max = bits >= 63 ? std::numeric_limits<std::int64_t>::max() : (std::int64_t(1) << bits) - 1;
      }
      if (v < min || v > max)
        throw fail(text + (text == std::to_string(v) ? "" : " (" + std::to_string(v) + ")") + " does not fit " +
                   t.name);
      if (lo && v < *lo) throw fail(text + " is below LowLimit " + *e.low_limit);
      if (hi && v > *hi) throw fail(text + " is above HighLimit " + *e.high_limit);
      return le_bytes(std::uint64_t(v), t.size);
    }
  }
  throw fail("unsupported data type");
}

std::vector<std::uint8_t> default_bytes(const Eds& eds, const EdsEntry& e, NodeId node) {
  return encode_value(eds, e, e.default_value, e.default_line ? e.default_line : e.line, node);
}

Eds parse_eds(std::string_view text, const std::string& name) {
  Reader r(text, name);
  Eds eds;
  eds.file = name;

  if (auto* s = r.section("FileInfo"))
    for (const auto& [k, key] : s->keys) eds.file_info[key.name] = key.value;

  auto* info = r.section("DeviceInfo");
  if (!info) r.fail(0, "no [DeviceInfo] section");
  auto text_of = [](const Section& s, const char* key) {
    const Key* k = s.get(key);
    return k ? k->value : std::string();
  };
  eds.device.vendor_name = text_of(*info, "VendorName");
  eds.device.product_name = text_of(*info, "ProductName");
  eds.device.order_code = text_of(*info, "OrderCode");
  eds.device.vendor_number = std::uint32_t(r.integer(*info, "VendorNumber", 0, 0xFFFFFFFF).value_or(0));
  eds.device.product_number = std::uint32_t(r.integer(*info, "ProductNumber", 0, 0xFFFFFFFF).value_or(0));
  eds.device.revision_number = std::uint32_t(r.integer(*info, "RevisionNumber", 0, 0xFFFFFFFF).value_or(0));
  for (unsigned rate : {10u, 20u, 50u, 125u, 250u, 500u, 800u, 1000u})
    if (r.integer(*info, "BaudRate_" + std::to_string(rate), 0, 1).value_or(0) == 1) eds.device.baud_rates.push_back(rate);
  eds.device.nr_of_rx_pdo = std::uint16_t(r.integer(*info, "NrOfRXPDO", 0, 512).value_or(0));
  eds.device.nr_of_tx_pdo = std::uint16_t(r.integer(*info, "NrOfTXPDO", 0, 512).value_or(0));
  eds.device.lss_supported = r.integer(*info, "LSS_Supported", 0, 1).value_or(0) == 1;

  if (auto* s = r.section("DeviceComissioning")) {
    DcfCommissioning c;
    c.line = s->line;
    if (auto v = r.integer(*s, "NodeID", 1, 127)) c.node_id = NodeId(*v);
    if (auto v = r.integer(*s, "Baudrate", 1, 1000)) c.baud_rate = unsigned(*v);
    c.node_name = text_of(*s, "NodeName");
    eds.commissioning = c;
  }

  // Sub-index sections by object, however their numbers are written ("1018sub1", "1018SUB01").
  std::map<std::uint16_t, std::map<std::uint8_t, Section*>> sub_sections;
  for (auto& [k, s] : r.all()) {
    const auto n = object_section_name(s.name);
    if (!n || !n->sub) continue;
    auto [it, inserted] = sub_sections[n->index].emplace(*n->sub, &s);
    if (!inserted)
      r.fail(s.line, "[" + s.name + "]: sub-index " + std::to_string(*n->sub) + " of 0x" + hex4(n->index) +
                         " again (first at line " + std::to_string(it->second->line) + ")");
  }

  // The object lists, then each listed object's section and its sub-index sections.
  for (const char* list : {"MandatoryObjects", "OptionalObjects", "ManufacturerObjects"}) {
    auto* s = r.section(list);
    if (!s) {
      if (std::string_view(list) == "MandatoryObjects") r.fail(0, "no [MandatoryObjects] section");
      continue;
    }
    const Key& count_key = r.required(*s, "SupportedObjects");
    const auto count = r.integer(*s, count_key, 0, 0xFFFF);
    std::vector<const Key*> listed(std::size_t(count), nullptr);
    for (const auto& [k, key] : s->keys) {
      if (k == "supportedobjects") continue;
      std::int64_t n = -1;
      try {
        n = std::all_of(k.begin(), k.end(), [](char c) { return std::isdigit(static_cast<unsigned char>(c)); })
                ? std::stoll(k)
                : -1;
      } catch (const std::exception&) {
        n = -1;
      }
      if (n < 1 || n > count)
        r.fail(key.line, "[" + s->name + "] " + key.name + ": expected a number from 1 to SupportedObjects=" +
                             std::to_string(count));
      listed[std::size_t(n - 1)] = &key;
    }
    for (std::size_t n = 0; n < listed.size(); ++n)
      if (!listed[n])
        r.fail(count_key.line, "[" + s->name + "] SupportedObjects=" + std::to_string(count) + " but " +
                                   std::to_string(n + 1) + "= is missing");
    for (const Key* key : listed) {
      const auto index = std::uint16_t(r.integer(*s, *key, 1, 0xFFFF));
      if (auto* other = eds.object(index))
        r.fail(key->line, "[" + s->name + "] " + key->name + "=" + key->value + ": 0x" + hex4(index) +
                              " is already listed in [" + other->list + "]");
      auto* os = r.section(hex4(index));
      if (!os) r.fail(key->line, "[" + s->name + "] " + key->name + "=" + key->value + ": no section [" + hex4(index) + "]");
      EdsObject o;
      o.index = index;
      o.list = list;
      o.line = os->line;
      o.name = r.required(*os, "ParameterName").value;
      o.object_type = std::uint8_t(r.integer(*os, "ObjectType", 0, 0xFF).value_or(0x07));
      if (os->get("CompactSubObj"))
        r.fail(os->get("CompactSubObj")->line,
               "[" + os->name + "] CompactSubObj is not supported: list the sub-indices as [" + hex4(index) +
                   "subN] sections");
      const bool has_subs = o.object_type == 0x08 || o.object_type == 0x09 || o.object_type == 0x06;
      const bool is_value = o.object_type == 0x07 || o.object_type == 0x02 || o.object_type == 0x05;
      if (!has_subs && !is_value)
        r.fail(os->get("ObjectType")->line, "[" + os->name + "] ObjectType: " + os->get("ObjectType")->value +
                                                " is not VAR (0x7), ARRAY (0x8), RECORD (0x9) or DOMAIN (0x2)");
      if (is_value) {
        EdsEntry e;
        e.index = index;
        read_value_keys(r, *os, e);
        o.entries.emplace(0, std::move(e));
      } else {
        const Key& sn = r.required(*os, "SubNumber");
        o.sub_number = std::uint8_t(r.integer(*os, sn, 1, 255));
        for (auto [sub, ss] : sub_sections[index]) {
          ss->used = true;
          EdsEntry e;
          e.index = index;
          e.sub = sub;
          if (auto t = r.integer(*ss, "ObjectType", 0, 0xFF); t && *t != 0x07)
            r.fail(ss->get("ObjectType")->line, "[" + ss->name + "] ObjectType: a sub-index is a VAR (0x7)");
          read_value_keys(r, *ss, e);
          o.entries.emplace(sub, std::move(e));
        }
        if (o.entries.size() != o.sub_number)
          r.fail(sn.line, "[" + os->name + "] SubNumber=" + sn.value + " but " + std::to_string(o.entries.size()) +
                              " [" + hex4(index) + "subN] sections");
      }
      eds.objects.emplace(index, std::move(o));
    }
  }

  // Every object section belongs to a listed object.
  for (auto& [k, s] : r.all()) {
    if (s.used) continue;
    const auto n = object_section_name(s.name);
    if (!n) continue;
    if (n->compact)
      r.fail(s.line, "[" + s.name + "]: CompactSubObj sections are not supported");
    if (!eds.object(n->index))
      r.fail(s.line, "[" + s.name + "]: object 0x" + hex4(n->index) +
                         " is not listed in [MandatoryObjects], [OptionalObjects] or [ManufacturerObjects]");
    r.fail(s.line, "[" + s.name + "]: 0x" + hex4(n->index) + " is not an ARRAY or RECORD with sub-indices");
  }

  for (const auto& [index, o] : eds.objects)
    for (const auto& [sub, e] : o.entries) check_values(eds, e);
  return eds;
}

Eds read_eds(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw EdsError(path.string(), 0, "cannot open the file");
  std::ostringstream text;
  text << in.rdbuf();
  return parse_eds(text.str(), path.string());
}

// ---- DCF download ----

namespace {
constexpr std::uint32_t pdo_disabled_bit = 0x80000000u;

bool is_pdo_index(std::uint16_t i) { return i >= 0x1400 && i <= 0x1BFF; }
}  // namespace

std::vector<DcfWrite> dcf_writes(const Eds& dcf, NodeId node) {
  std::vector<DcfWrite> out;
  auto given = [&](const EdsEntry* e) { return e && e->parameter_value && e->writable(); };
  auto add = [&](const EdsEntry& e, std::vector<std::uint8_t> data, int line, std::string note) {
    out.push_back(DcfWrite{&e, e.index, e.sub, std::move(data), line, std::move(note)});
  };
  auto add_given = [&](const EdsEntry& e) {
    add(e, encode_value(dcf, e, *e.parameter_value, e.parameter_line, node), e.parameter_line, "");
  };
  for (const auto& [index, o] : dcf.objects) {
    if (is_pdo_index(index)) continue;
    for (const auto& [sub, e] : o.entries)
      if (given(&e)) add_given(e);
  }
  for (std::uint16_t comm_base : {std::uint16_t(0x1400), std::uint16_t(0x1800)}) {
    for (std::uint16_t n = 0; n < 0x200; ++n) {
      const auto comm = std::uint16_t(comm_base + n), map = std::uint16_t(comm_base + 0x200 + n);
      const auto* co = dcf.object(comm);
      const auto* mo = dcf.object(map);
      std::vector<const EdsEntry*> comm_given, map_given;
      if (co)
        for (const auto& [sub, e] : co->entries)
          if (given(&e)) comm_given.push_back(&e);
      if (mo)
        for (const auto& [sub, e] : mo->entries)
          if (given(&e)) map_given.push_back(&e);
      if (comm_given.empty() && map_given.empty()) continue;
      const EdsEntry* cob = co ? dcf.find(comm, 1) : nullptr;
      std::optional<std::vector<std::uint8_t>> final_cob;
      if (cob && cob->writable()) {
        const bool cob_given = given(cob);
        const auto& text = cob_given ? *cob->parameter_value : cob->default_value;
        const int line = cob_given ? cob->parameter_line : cob->default_line;
        auto bytes = encode_value(dcf, *cob, text, line, node);
        const auto disabled = std::uint32_t(from_le(bytes)) | pdo_disabled_bit;
        add(*cob, le_bytes(disabled, 4), 0, "disabled while the PDO is set up");
        final_cob = bytes;
      }
      const EdsEntry* count = mo ? dcf.find(map, 0) : nullptr;
      const bool count_given = given(count);
      if (count_given) add(*count, le_bytes(0, count->type().size), 0, "mapping cleared while it is written");
      for (const auto* e : map_given)
        if (e->sub != 0) add_given(*e);
      if (count_given) add_given(*count);
      for (const auto* e : comm_given)
        if (e->sub != 1) add_given(*e);
      if (final_cob) {
        if (given(cob)) add(*cob, *final_cob, cob->parameter_line, "");
        else add(*cob, *final_cob, 0, "restored as in DefaultValue");
      }
    }
  }
  return out;
}

void download_dcf(Master& master, NodeId node, const Eds& dcf, std::vector<DcfWrite> writes,
                  std::function<void(const DcfWrite&)> each, DoneHandler done) {
  struct State {
    std::vector<DcfWrite> writes;
    std::size_t next = 0;
    std::function<void(const DcfWrite&)> each;
    DoneHandler done;
    std::string file;
    std::function<void()> step;
  };
  auto st = std::make_shared<State>();
  st->writes = std::move(writes);
  st->each = std::move(each);
  st->done = std::move(done);
  st->file = dcf.file;
  std::weak_ptr<State> weak = st;
  st->step = [&master, node, weak] {
    auto self = weak.lock();
    if (!self) return;
    if (self->next == self->writes.size()) {
      return self->done(Status::success());
    }
    const auto& w = self->writes[self->next];
    master.sdo_download(node, w.index, w.sub, w.data, [self](const Status& s) {
      const auto& written = self->writes[self->next];
      if (!s) {
        const int line = written.line ? written.line : (written.entry ? written.entry->line : 0);
        const std::string where = line > 0 ? self->file + ":" + std::to_string(line) : self->file;
        return self->done(Status::failure(s.code,
                                    where + ": " + (written.entry ? written.entry->name : object_name(written.index, written.sub)) +
                                        (written.note.empty() ? "" : " (" + written.note + ")") + ": " + s.message,
                                    s.abort_code));
      }
      if (self->each) self->each(written);
      ++self->next;
      self->step();
    });
  };
  st->step();
}

}  // namespace cellvisor::canopen
