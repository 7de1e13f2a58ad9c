// Electronic Data Sheets and Device Configuration Files (CiA 306): the INI text a CANopen device
// is described by. read_eds() parses and checks one; every error names the file and line
// ("drive.eds:42: [6081] DataType: unknown data type 0x0099"). Values stay as written ("$NODEID+0x180")
// until encode_value() turns them into the bytes an SDO transfer carries, for one node id.
//
// dcf_writes() orders a DCF's ParameterValues the way a device accepts them (PDOs disabled and
// their mapping count cleared while they are remapped), and download_dcf() writes them by SDO.
#pragma once

#include <cellvisor/canopen/master.hpp>
#include <cellvisor/canopen/object_dictionary.hpp>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace cellvisor::canopen {

// "file:line: what"; line 0 when the error concerns the whole file.
class EdsError : public std::runtime_error {
 public:
  EdsError(const std::string& file, int line, const std::string& what);
  const std::string& file() const { return file_; }
  int line() const { return line_; }

 private:
  std::string file_;
  int line_;
};

// A CiA 301 data type, by its code (DataType in an EDS).
struct EdsDataType {
  std::uint16_t code = 0;
  const char* name = "";  // "UNSIGNED32"
  enum class Kind { boolean, integer, real, visible_string, octet_string, unicode_string, domain, time } kind{};
  std::size_t size = 0;  // bytes; 0 for strings and domains
  bool is_signed = false;
};
// nullptr for a code CiA 301 does not define as a basic type.
const EdsDataType* eds_data_type(std::uint16_t code);

// One value of the dictionary: a VAR object, or one sub-index of an ARRAY or RECORD.
struct EdsEntry {
  std::uint16_t index = 0;
  std::uint8_t sub = 0;
  std::string name;                    // ParameterName
  std::uint16_t data_type = 0;         // DataType
  std::string access_type;             // AccessType, lower case: ro wo rw rwr rww const
  std::string default_value;           // DefaultValue as written; may use $NODEID
  std::optional<std::string> low_limit, high_limit;
  bool pdo_mapping = false;            // PDOMapping
  std::optional<std::string> parameter_value;  // ParameterValue (DCF)
  std::optional<std::string> denotation;       // Denotation (DCF)
  int line = 0;                        // of the section header
  int default_line = 0, parameter_line = 0, low_line = 0, high_line = 0;

  const EdsDataType& type() const;     // checked when read
  Access access() const;               // rwr and rww are rw
  bool readable() const;               // not wo
  bool writable() const;               // rw, rwr, rww, wo
};

// One index: its object type and its values (a VAR has its one value at sub 0).
struct EdsObject {
  std::uint16_t index = 0;
  std::string name;
  std::uint8_t object_type = 0x07;     // 0x07 VAR, 0x08 ARRAY, 0x09 RECORD, 0x02 DOMAIN
  std::uint8_t sub_number = 0;         // SubNumber (ARRAY, RECORD)
  std::string list;                    // "MandatoryObjects", "OptionalObjects" or "ManufacturerObjects"
  int line = 0;
  std::map<std::uint8_t, EdsEntry> entries;
};

struct EdsDeviceInfo {
  std::string vendor_name, product_name, order_code;
  std::uint32_t vendor_number = 0, product_number = 0, revision_number = 0;
  std::vector<unsigned> baud_rates;    // kbit/s, from BaudRate_NNN=1
  std::uint16_t nr_of_rx_pdo = 0, nr_of_tx_pdo = 0;
  bool lss_supported = false;
};

// [DeviceComissioning] of a DCF (CiA 306 spells it with one m).
struct DcfCommissioning {
  std::optional<NodeId> node_id;       // NodeID
  std::optional<unsigned> baud_rate;   // Baudrate, kbit/s
  std::string node_name;               // NodeName
  int line = 0;
};

struct Eds {
  std::string file;                    // as given to read_eds / parse_eds, for messages
  std::map<std::string, std::string> file_info;  // [FileInfo], keys as written
  EdsDeviceInfo device;
  std::optional<DcfCommissioning> commissioning;
  std::map<std::uint16_t, EdsObject> objects;

  const EdsObject* object(std::uint16_t index) const;
  const EdsEntry* find(std::uint16_t index, std::uint8_t sub) const;
  // "file:line" of an entry's key (DefaultValue, ParameterValue...), for messages.
  std::string where(int line) const;
};

Eds read_eds(const std::filesystem::path& path);
// `name` stands for the file in messages.
Eds parse_eds(std::string_view text, const std::string& name);

// The integer an EDS value stands for: decimal, 0x hex or 0-prefixed octal, optionally signed,
// with $NODEID terms added or subtracted ("$NODEID+0x180", "0x80000200+$NODEID"). Throws
// std::invalid_argument saying what is wrong.
std::int64_t eval_integer(std::string_view text, NodeId node);

// The bytes of `text` as a value of the entry's type, little-endian; $NODEID is `node` (0 when
// the node is not known yet: then a value using it is an error). Strings are taken as written;
// octet strings and domains as hex digits. Checks the type's range and the entry's limits.
// Throws EdsError at `line`.
std::vector<std::uint8_t> encode_value(const Eds& eds, const EdsEntry& entry, const std::string& text, int line,
                                       NodeId node);
// The entry's DefaultValue encoded.
std::vector<std::uint8_t> default_bytes(const Eds& eds, const EdsEntry& entry, NodeId node);

// ---- DCF download ----
struct DcfWrite {
  const EdsEntry* entry = nullptr;
  std::uint16_t index = 0;
  std::uint8_t sub = 0;
  std::vector<std::uint8_t> data;
  int line = 0;      // where the value comes from (0 for the steps a remap adds)
  std::string note;  // for the added steps: "disabled while remapped", "mapping cleared"
};
// The writes that put every writable ParameterValue of the DCF into the node, in an order it
// accepts: other objects by index and sub-index, then each PDO with a value given: its COB-ID
// with bit 31 set, its mapping count 0, the mapping entries, the count, the other communication
// parameters, the COB-ID as given. Read-only and const values are left out. Throws EdsError.
std::vector<DcfWrite> dcf_writes(const Eds& dcf, NodeId node);

// Writes them one at a time; `each` hears every completed write; the first failure ends it with
// a Status whose message names the file, line, object and parameter. `done` gets success after
// the last write.
void download_dcf(Master& master, NodeId node, const Eds& dcf, std::vector<DcfWrite> writes,
                  std::function<void(const DcfWrite&)> each, DoneHandler done);

}  // namespace cellvisor::canopen
