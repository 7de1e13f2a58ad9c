// The EDS/DCF reader: the shipped EDS against the simulator's dictionary, the format's corners,
// located errors, and a DCF downloaded into a simulated drive, frame by frame.
#include "cell.hpp"
#include "wire.hpp"

#include <cellvisor/canopen/eds.hpp>

#include <fstream>

using namespace cotest;

namespace {

const std::string shipped_eds = CELLVISOR_SOURCE_DIR "/sdk/canopen/data/cellvisor-drive-sim.eds";

// A small EDS that is valid as it stands; tests change one line of it at a time.
const std::string small_eds = R"(; a comment
[FileInfo]
FileName=small.eds
[DeviceInfo]
VendorName=ACME
VendorNumber=0x1234
ProductName=Axis
ProductNumber=7
RevisionNumber=0x00020001
BaudRate_250=1
BaudRate_1000=1
NrOfRXPDO=1
NrOfTXPDO=1
[MandatoryObjects]
SupportedObjects=3
1=0x1000
2=0x1001
3=0x1018
[OptionalObjects]
SupportedObjects=4
1=0x1017
2=0x1400
3=0x1600
4=0x6081
[ManufacturerObjects]
SupportedObjects=1
1=0x2000
[1000]
ParameterName=Device type
ObjectType=0x7
DataType=0x0007
AccessType=ro
DefaultValue=0x00020192
PDOMapping=0
[1001]
ParameterName=Error register
DataType=0x0005
AccessType=ro
DefaultValue=0
[1017]
ParameterName=Producer heartbeat time
DataType=0x0006
AccessType=rw
DefaultValue=0
[1018]
ParameterName=Identity
ObjectType=0x9
SubNumber=2
[1018sub0]
ParameterName=Highest sub-index supported
DataType=0x0005
AccessType=ro
DefaultValue=1
[1018sub1]
ParameterName=Vendor-ID
DataType=0x0007
AccessType=ro
DefaultValue=0x1234
[1400]
ParameterName=RPDO1 communication parameter
ObjectType=0x9
SubNumber=3
[1400sub0]
ParameterName=Highest sub-index supported
DataType=0x0005
AccessType=ro
DefaultValue=2
[1400sub1]
ParameterName=COB-ID
DataType=0x0007
AccessType=rw
DefaultValue=$NODEID+0x200
[1400sub2]
ParameterName=Transmission type
DataType=0x0005
AccessType=rw
DefaultValue=255
[1600]
ParameterName=RPDO1 mapping parameter
ObjectType=0x9
SubNumber=3
[1600sub0]
ParameterName=Number of mapped objects
DataType=0x0005
AccessType=rw
DefaultValue=1
[1600sub1]
ParameterName=Mapped object 1
DataType=0x0007
AccessType=rw
DefaultValue=0x60400010
[1600sub2]
ParameterName=Mapped object 2
DataType=0x0007
AccessType=rw
DefaultValue=0
[6081]
ParameterName=Profile velocity
DataType=0x0007
AccessType=rww
DefaultValue=1000
LowLimit=1
HighLimit=200000
PDOMapping=1
[2000]
ParameterName=Label
DataType=0x0009
AccessType=rw
DefaultValue=axis one
)";

// small_eds with the first occurrence of `from` replaced.
std::string with(const std::string& from, const std::string& to, std::string text = small_eds) {
  const auto at = text.find(from);
  if (at == std::string::npos) throw std::logic_error("small_eds has no \"" + from + "\"");
  return text.replace(at, from.size(), to);
}

std::string error_of(const std::string& text) {
  try {
    parse_eds(text, "small.eds");
  } catch (const EdsError& e) {
    return e.what();
  }
  return "no error";
}

using wire::hex;

}  // namespace

TEST(Eds, ShippedEdsAgreesWithTheSimulator) {
  const Eds eds = read_eds(shipped_eds);
  EXPECT_EQ(eds.device.vendor_number, 0x00000CE1u);
  EXPECT_EQ(eds.device.product_number, 0x00000402u);
  EXPECT_EQ(eds.device.revision_number, 0x00010000u);
  EXPECT_EQ(eds.device.product_name, "cellvisor drive-sim");
  EXPECT_EQ(eds.device.nr_of_rx_pdo, 4);
  EXPECT_EQ(eds.device.nr_of_tx_pdo, 4);
  for (NodeId node : {NodeId(1), NodeId(3), NodeId(127)}) {
    VirtualCell cell;
    auto& sim = cell.add_drive({.node = node});
    std::size_t compared = 0;
    for (const auto& [key, o] : sim.dictionary().entries()) {
      const std::string what = object_name(o.index, o.sub) + " " + o.name + " (node " + std::to_string(node) + ")";
      const EdsEntry* e = eds.find(o.index, o.sub);
      ASSERT_NE(e, nullptr) << what << " is missing from the EDS";
      EXPECT_EQ(e->name, o.name) << what;
      EXPECT_EQ(e->data_type, std::uint16_t(o.type)) << what;
      EXPECT_EQ(e->access(), o.access) << what;
      EXPECT_EQ(e->pdo_mapping, o.pdo_mappable) << what;
      EXPECT_EQ(hex(default_bytes(eds, *e, node)), hex(o.value)) << what << ": DefaultValue " << e->default_value;
      EXPECT_EQ(e->low_limit.has_value(), o.min.has_value()) << what;
      if (e->low_limit && o.min) {
        EXPECT_EQ(eval_integer(*e->low_limit, node), *o.min) << what;
      }
      EXPECT_EQ(e->high_limit.has_value(), o.max.has_value()) << what;
      if (e->high_limit && o.max) {
        EXPECT_EQ(eval_integer(*e->high_limit, node), *o.max) << what;
      }
      ++compared;
    }
    std::size_t in_eds = 0;
    for (const auto& [index, o] : eds.objects) {
      for (const auto& [sub, e] : o.entries) {
        ++in_eds;
        EXPECT_NE(sim.dictionary().find(index, sub), nullptr) << object_name(index, sub) << " is only in the EDS";
      }
      // ARRAY and RECORD: sub-index 0 says how far the sub-indices go (in a PDO mapping it
      // counts the entries in use instead).
      const bool mapping = (index >= 0x1600 && index <= 0x17FF) || (index >= 0x1A00 && index <= 0x1BFF);
      if (o.object_type != 0x07 && !mapping) {
        EXPECT_EQ(eval_integer(o.entries.at(0).default_value, node), o.entries.rbegin()->first)
            << object_name(index, 0);
      }
    }
    EXPECT_EQ(in_eds, compared);
    EXPECT_GT(compared, 100u);
  }
}

TEST(Eds, ReadsObjectsValuesAndTheirForms) {
  const Eds eds = parse_eds(small_eds, "small.eds");
  EXPECT_EQ(eds.file_info.at("FileName"), "small.eds");
  EXPECT_EQ(eds.device.vendor_name, "ACME");
  EXPECT_EQ(eds.device.vendor_number, 0x1234u);
  EXPECT_EQ(eds.device.revision_number, 0x00020001u);
  EXPECT_EQ(eds.device.baud_rates, (std::vector<unsigned>{250, 1000}));
  EXPECT_FALSE(eds.commissioning);
  ASSERT_EQ(eds.objects.size(), 8u);
  EXPECT_EQ(eds.object(0x1000)->list, "MandatoryObjects");
  EXPECT_EQ(eds.object(0x2000)->list, "ManufacturerObjects");
  const auto* id = eds.object(0x1018);
  ASSERT_NE(id, nullptr);
  EXPECT_EQ(id->object_type, 0x09);
  EXPECT_EQ(id->sub_number, 2);
  EXPECT_EQ(id->name, "Identity");
  EXPECT_EQ(id->entries.size(), 2u);
  const auto* v = eds.find(0x6081, 0);
  ASSERT_NE(v, nullptr);
  EXPECT_EQ(v->name, "Profile velocity");
  EXPECT_EQ(v->type().name, std::string("UNSIGNED32"));
  EXPECT_EQ(v->access_type, "rww");
  EXPECT_EQ(v->access(), Access::rw);
  EXPECT_TRUE(v->writable());
  EXPECT_TRUE(v->pdo_mapping);
  EXPECT_EQ(v->low_limit, "1");
  EXPECT_EQ(v->high_limit, "200000");
  EXPECT_EQ(v->line, 97);
  EXPECT_EQ(v->default_line, 101);
  EXPECT_EQ(eds.object(0x1001)->object_type, 0x07) << "VAR when ObjectType is not given";
  EXPECT_EQ(hex(default_bytes(eds, *eds.find(0x1400, 1), 5)), "05020000");
  EXPECT_EQ(hex(default_bytes(eds, *eds.find(0x2000, 0), 5)), "61786973206F6E65");
  EXPECT_EQ(eds.find(0x1018, 2), nullptr);
  EXPECT_EQ(eds.find(0x1017, 1), nullptr);
  // Windows line ends, a byte-order mark, keys in any case and sub-indices written with zeros.
  std::string crlf = "\xEF\xBB\xBF";
  for (char c : with("[1018sub1]\nParameterName", "[1018SUB01]\nparametername")) {
    if (c == '\n') crlf += '\r';
    crlf += c;
  }
  const Eds again = parse_eds(crlf, "crlf.eds");
  ASSERT_NE(again.find(0x1018, 1), nullptr);
  EXPECT_EQ(again.find(0x1018, 1)->name, "Vendor-ID");
  EXPECT_EQ(again.find(0x6081, 0)->line, 97);
}

TEST(Eds, IntegerExpressions) {
  EXPECT_EQ(eval_integer("$NODEID+0x180", 5), 0x185);
  EXPECT_EQ(eval_integer("0x80000200 + $NODEID", 0x7F), 0x8000027F);
  EXPECT_EQ(eval_integer("$nodeid", 9), 9);
  EXPECT_EQ(eval_integer("-100", 0), -100);
  EXPECT_EQ(eval_integer("010", 0), 8) << "a leading 0 is octal in CiA 306";
  EXPECT_EQ(eval_integer("0", 0), 0);
  EXPECT_EQ(eval_integer(" 0x7fffffffffffffff ", 0), std::numeric_limits<std::int64_t>::max());
  const std::pair<const char*, const char*> bad[] = {
      {"", "no value"},
      {"0x", "\"0x\": \"0x\" is not a hexadecimal number"},
      {"12abc", "\"12abc\": \"12abc\" is not a decimal number"},
      {"089", "\"089\": \"089\" is not a octal number"},
      {"$NODEID+0x180", "\"$NODEID+0x180\" uses $NODEID but no node id is known"},
      {"1+", "\"1+\": a term is missing"},
      {"1 2", "\"1 2\": expected + or - before \"2\""},
      {"0x10000000000000000", "\"0x10000000000000000\" is too large"},
  };
  for (const auto& [text, message] : bad) {
    try {
      eval_integer(text, 0);
      ADD_FAILURE() << text << ": no error";
    } catch (const std::invalid_argument& e) {
      EXPECT_EQ(std::string(e.what()), message) << text;
    }
  }
}

TEST(Eds, ValuesAreCheckedAgainstTheirTypeAndLimits) {
  const Eds eds = parse_eds(small_eds, "small.eds");
  const auto& hb = *eds.find(0x1017, 0);
  EXPECT_EQ(hex(encode_value(eds, hb, "0x64", 9, 1)), "6400");
  const std::pair<std::string, std::string> bad[] = {
      {"65536", "small.eds:9: 0x1017:00 Producer heartbeat time: 65536 does not fit UNSIGNED16"},
      {"-1", "small.eds:9: 0x1017:00 Producer heartbeat time: -1 does not fit UNSIGNED16"},
      {"0x10000", "small.eds:9: 0x1017:00 Producer heartbeat time: 0x10000 (65536) does not fit UNSIGNED16"},
      {"ten", "small.eds:9: 0x1017:00 Producer heartbeat time: \"ten\": \"ten\" is not a decimal number"},
  };
  for (const auto& [text, message] : bad) {
    try {
      encode_value(eds, hb, text, 9, 1);
      ADD_FAILURE() << text << ": no error";
    } catch (const EdsError& e) {
      EXPECT_EQ(std::string(e.what()), message);
      EXPECT_EQ(e.line(), 9);
    }
  }
  const auto& pv = *eds.find(0x6081, 0);
  EXPECT_EQ(hex(encode_value(eds, pv, "200000", 1, 1)), "400D0300");
  EXPECT_THROW(encode_value(eds, pv, "200001", 1, 1), EdsError);
  try {
    encode_value(eds, pv, "0", 12, 1);
    ADD_FAILURE() << "no error";
  } catch (const EdsError& e) {
    EXPECT_EQ(std::string(e.what()), "small.eds:12: 0x6081:00 Profile velocity: 0 is below LowLimit 1");
  }
}

TEST(Eds, ErrorsNameTheFileAndLine) {
  const std::pair<std::string, std::string> cases[] = {
      {with("[1017]", "[1017"), "small.eds:40: a section header must end with ']'"},
      {with("DataType=0x0006", "DataType 0x0006"), "small.eds:42: expected [section] or key=value, not \"DataType 0x0006\""},
      {with("[DeviceInfo]", "[FileInfo]"), "small.eds:4: section [FileInfo] again (first at line 2)"},
      {with("VendorName=ACME", "VendorName=ACME\nvendorname=B"), "small.eds:6: [DeviceInfo] vendorname again (first at line 5)"},
      {"FileName=x\n" + small_eds, "small.eds:1: key FileName before the first [section]"},
      {with("[DeviceInfo]", "[Device]"), "small.eds: no [DeviceInfo] section"},
      {with("VendorNumber=0x1234", "VendorNumber=0x1G"),
       "small.eds:6: [DeviceInfo] VendorNumber: \"0x1G\": \"0x1G\" is not a hexadecimal number"},
      {with("SupportedObjects=3", "SupportedObjects=4"), "small.eds:15: [MandatoryObjects] SupportedObjects=4 but 4= is missing"},
      {with("3=0x1018", "4=0x1018"), "small.eds:18: [MandatoryObjects] 4: expected a number from 1 to SupportedObjects=3"},
      {with("4=0x6081", "4=0x1018"), "small.eds:24: [OptionalObjects] 4=0x1018: 0x1018 is already listed in [MandatoryObjects]"},
      {with("4=0x6081", "4=0x6082"), "small.eds:24: [OptionalObjects] 4=0x6082: no section [6082]"},
      {with("[2000]", "[2001]"),
       "small.eds:27: [ManufacturerObjects] 1=0x2000: no section [2000]"},
      {with("SupportedObjects=1\n1=0x2000", "SupportedObjects=0"),
       "small.eds:104: [2000]: object 0x2000 is not listed in [MandatoryObjects], [OptionalObjects] or [ManufacturerObjects]"},
      {with("ParameterName=Device type\n", ""), "small.eds:28: [1000] has no ParameterName"},
      {with("DataType=0x0007\nAccessType=ro\nDefaultValue=0x00020192", "DataType=0x0099\nAccessType=ro\nDefaultValue=0x00020192"),
       "small.eds:31: [1000] DataType: unknown data type 0x0099"},
      {with("AccessType=ro", "AccessType=read"), "small.eds:32: [1000] AccessType: \"read\" is not ro, wo, rw, rwr, rww or const"},
      {with("PDOMapping=0", "PDOMapping=2"), "small.eds:34: [1000] PDOMapping: 2 is outside 0..1"},
      {with("ObjectType=0x7", "ObjectType=0x4"),
       "small.eds:30: [1000] ObjectType: 0x4 is not VAR (0x7), ARRAY (0x8), RECORD (0x9) or DOMAIN (0x2)"},
      {with("SubNumber=2", "SubNumber=3"), "small.eds:48: [1018] SubNumber=3 but 2 [1018subN] sections"},
      {with("[1018sub1]", "[1018sub0]"), "small.eds:54: section [1018sub0] again (first at line 49)"},
      {with("[1018sub1]", "[1018sub00]"), "small.eds:54: [1018sub00]: sub-index 0 of 0x1018 again (first at line 49)"},
      {with("[1001]", "[1001]\nCompactSubObj=2"), "small.eds:36: [1001] CompactSubObj is not supported: list the sub-indices as [1001subN] sections"},
      {with("[1400sub0]", "[1017sub0]\nParameterName=x\n[1400sub0]"), "small.eds:63: [1017sub0]: 0x1017 is not an ARRAY or RECORD with sub-indices"},
      {with("DefaultValue=1000", "DefaultValue=300000"), "small.eds:101: 0x6081:00 Profile velocity: 300000 is above HighLimit 200000"},
      {with("DefaultValue=$NODEID+0x200", "DefaultValue=$NODEID+"), "small.eds:72: 0x1400:01 COB-ID: \"$NODEID+\": a term is missing"},
      {with("[DeviceInfo]", "[DeviceComissioning]\nNodeID=128\n[DeviceInfo]"),
       "small.eds:5: [DeviceComissioning] NodeID: 128 is outside 1..127"},
  };
  for (const auto& [text, message] : cases) EXPECT_EQ(error_of(text), message);
  try {
    read_eds("/nonexistent/drive.eds");
    ADD_FAILURE() << "no error";
  } catch (const EdsError& e) {
    EXPECT_EQ(std::string(e.what()), "/nonexistent/drive.eds: cannot open the file");
  }
}

TEST(Dcf, ParameterValuesAndCommissioning) {
  const std::string dcf_text = with("[DeviceInfo]", "[DeviceComissioning]\nNodeID=0x05\nBaudrate=500\nNodeName=x-axis\n[DeviceInfo]",
                                    with("DefaultValue=0\n[1018]", "DefaultValue=0\nParameterValue=100\nDenotation=fast\n[1018]"));
  const Eds dcf = parse_eds(dcf_text, "axis.dcf");
  ASSERT_TRUE(dcf.commissioning);
  EXPECT_EQ(dcf.commissioning->node_id, 5);
  EXPECT_EQ(dcf.commissioning->baud_rate, 500u);
  EXPECT_EQ(dcf.commissioning->node_name, "x-axis");
  const auto& hb = *dcf.find(0x1017, 0);
  EXPECT_EQ(hb.parameter_value, "100");
  EXPECT_EQ(hb.denotation, "fast");
  EXPECT_EQ(hb.parameter_line, 49);
  EXPECT_EQ(error_of(with("DefaultValue=0\n[1018]", "DefaultValue=0\nParameterValue=70000\n[1018]")),
            "small.eds:45: 0x1017:00 Producer heartbeat time: 70000 does not fit UNSIGNED16");
}

namespace {

// The simulator's own EDS with ParameterValues added, as a configuration tool would write a DCF.
std::string sim_dcf(const std::vector<std::pair<std::string, std::string>>& values) {
  std::ifstream in(shipped_eds);
  std::stringstream ss;
  ss << in.rdbuf();
  std::string text = ss.str();
  for (const auto& [section, value] : values) {
    const auto at = text.find("[" + section + "]\n");
    if (at == std::string::npos) throw std::logic_error("no section " + section);
    const auto end = text.find("\n\n", at);
    text.insert(end + 1, "ParameterValue=" + value + "\n");
  }
  return text;
}

}  // namespace

TEST(Dcf, WritesInAnOrderTheDriveAccepts) {
  const Eds dcf = parse_eds(sim_dcf({{"1017", "100"},
                                     {"1A01sub0", "2"},
                                     {"1A01sub1", "0x60640020"},
                                     {"1A01sub2", "0x606C0020"},
                                     {"1801sub1", "$NODEID+0x280"},
                                     {"1801sub2", "1"},
                                     {"1000", "0x00020192"},  // read-only: left out
                                     {"6081", "50000"}}),
                            "drive.dcf");
  std::vector<std::string> order;
  for (const auto& w : dcf_writes(dcf, 4))
    order.push_back(object_name(w.index, w.sub) + "=" + hex(w.data) + (w.note.empty() ? "" : " (" + w.note + ")"));
  EXPECT_EQ(order, (std::vector<std::string>{
                       "0x1017:00=6400",
                       "0x6081:00=50C30000",
                       "0x1801:01=84020080 (disabled while the PDO is set up)",
                       "0x1A01:00=00 (mapping cleared while it is written)",
                       "0x1A01:01=20006460",
                       "0x1A01:02=20006C60",
                       "0x1A01:00=02",
                       "0x1801:02=01",
                       "0x1801:01=84020000",
                   }));
}

TEST(Dcf, DownloadIntoTheSimulatedDriveFrameByFrame) {
  VirtualCell cell;
  auto& sim = cell.add_drive({.node = 4});
  auto spy = can::open_bus(cell.uri, cell.io.get_executor(), cell.clock);
  std::vector<std::string> seen;
  spy->on_receive([&](const can::Frame& f) { seen.push_back(can::to_string(f)); });
  sim.power_on();
  cell.run_for(10ms);
  seen.clear();
  const Eds dcf = parse_eds(sim_dcf({{"1017", "100"}, {"1A01sub0", "1"}, {"1A01sub1", "0x60640020"}, {"1801sub1", "$NODEID+0x280"}}),
                            "drive.dcf");
  std::vector<std::string> reported;
  auto s = cell.await([&](DoneHandler d) {
    download_dcf(*cell.master, 4, dcf, dcf_writes(dcf, 4),
                 [&](const DcfWrite& w) { reported.push_back(object_name(w.index, w.sub)); }, d);
  });
  ASSERT_TRUE(s) << s.message;
  EXPECT_EQ(reported, (std::vector<std::string>{"0x1017:00", "0x1801:01", "0x1A01:00", "0x1A01:01", "0x1A01:00", "0x1801:01"}));
  EXPECT_EQ(seen, (std::vector<std::string>{
                      "604#2B17100064000000", "584#6017100000000000",  // heartbeat 100 ms
                      "604#2301180184020080", "584#6001180100000000",  // TPDO2 disabled
                      "604#2F011A0000000000", "584#60011A0000000000",  // mapping cleared
                      "604#23011A0120006460", "584#60011A0100000000",  // 0x6064, 32 bits
                      "604#2F011A0001000000", "584#60011A0000000000",  // one entry
                      "604#2301180184020000", "584#6001180100000000",  // enabled as 0x284
                  }))
      << ::testing::PrintToString(seen);
  EXPECT_EQ(sim.dictionary().get(0x1017, 0), 100u);
  EXPECT_EQ(sim.dictionary().get(0x1801, 1), 0x284u);
  EXPECT_EQ(sim.dictionary().get(0x1A01, 1), 0x60640020u);
}

TEST(Dcf, TheFirstAbortStopsTheDownloadInWords) {
  VirtualCell cell;
  cell.add_drive({.node = 2}).power_on();
  cell.run_for(10ms);
  // 0x6081 may not exceed 0x607F (200000): the drive refuses, the reader's limits do not know it.
  const Eds dcf = parse_eds(sim_dcf({{"1017", "50"}, {"6081", "300000"}, {"6083", "1000"}}), "drive.dcf");
  const int line = dcf.find(0x6081, 0)->parameter_line;
  std::vector<std::string> reported;
  auto s = cell.await([&](DoneHandler d) {
    download_dcf(*cell.master, 2, dcf, dcf_writes(dcf, 2),
                 [&](const DcfWrite& w) { reported.push_back(object_name(w.index, w.sub)); }, d);
  });
  EXPECT_EQ(s.code, "sdo_abort");
  EXPECT_EQ(s.abort_code, 0x06090031u);
  EXPECT_EQ(s.message, "drive.dcf:" + std::to_string(line) +
                           ": profile velocity: node 2: SDO download 0x6081:00 aborted by the node: value of "
                           "parameter written too high (0x06090031)");
  EXPECT_EQ(reported, (std::vector<std::string>{"0x1017:00"})) << "0x6083 is not written after the abort";
  EXPECT_EQ(cell.drives[0]->dictionary().get(0x6083, 0), 400'000u);
}

#ifdef CELLVISOR_CANHUB
#include "process.hpp"

// cellvisor-co with the EDS and a DCF, against cellvisor-drive-sim in another process on a
// cellvisor-canhub bus.
TEST(EdsTools, CellvisorCoReadsByTheEdsAndDownloadsADcf) {
  cotest::Process hub({CELLVISOR_CANHUB, "--listen", "127.0.0.1:0", "--quiet"});
  const auto listening = hub.read_line(5s);
  ASSERT_TRUE(listening) << "cellvisor-canhub did not start";
  const std::string uri = "socketcand:127.0.0.1:" + listening->substr(listening->rfind(':') + 1) + "/eds";
  cotest::Process sim({CELLVISOR_DRIVE_SIM, "--bus", uri, "--node", "6"});
  ASSERT_EQ(sim.read_line(10s), "cellvisor-drive-sim: node 6 booted on " + uri);
  const std::string co = std::string(CELLVISOR_CO) + " --bus " + uri;

  auto [out, rc] = cotest::run_command(co + " --eds " + shipped_eds + " sdo read 6 1018 4");
  EXPECT_EQ(rc, 0);
  EXPECT_EQ(out, "0x1018:04 serial number = 6 (0x00000006)\n");
  std::tie(out, rc) = cotest::run_command(co + " --eds " + shipped_eds + " sdo read 6 6061 0 u8");
  EXPECT_EQ(out, "0x6061:00 modes of operation display = 0 (0x00)\n") << "a TYPE given wins over the EDS";
  std::tie(out, rc) = cotest::run_command(co + " --eds " + shipped_eds + " sdo read 6 2000 0 2>&1");
  EXPECT_EQ(rc, 1);
  EXPECT_EQ(out, "cellvisor-co: 0x2000:00 is not in " + shipped_eds + "; read as hex\n"
                 "cellvisor-co: node 6: SDO upload 0x2000:00 aborted by the node: object does not exist in the "
                 "object dictionary (0x06020000) [sdo_abort]\n");

  // sdo write takes the type from the EDS and checks the value before anything is sent.
  std::tie(out, rc) = cotest::run_command(co + " --eds " + shipped_eds + " sdo write 6 6083 0 5000");
  EXPECT_EQ(rc, 0);
  EXPECT_EQ(out, "0x6083:00 written\n");
  std::tie(out, rc) = cotest::run_command(co + " --eds " + shipped_eds + " sdo read 6 6083 0");
  EXPECT_EQ(out, "0x6083:00 profile acceleration = 5000 (0x00001388)\n");
  std::tie(out, rc) = cotest::run_command(co + " --eds " + shipped_eds + " sdo write 6 6083 0 0 2>&1");
  EXPECT_EQ(rc, 2);
  EXPECT_EQ(out, "cellvisor-co: " + shipped_eds + ": 0x6083:00 profile acceleration: 0 is below LowLimit 1\n");
  std::tie(out, rc) = cotest::run_command(co + " --eds " + shipped_eds + " sdo write 6 1018 1 7 2>&1");
  EXPECT_EQ(rc, 2);
  EXPECT_EQ(out, "cellvisor-co: 0x1018:01 vendor-ID is ro in " + shipped_eds + "; not written\n");
  std::tie(out, rc) = cotest::run_command(co + " --eds " + shipped_eds + " sdo write 6 2000 0 7 2>&1");
  EXPECT_EQ(rc, 2);
  EXPECT_EQ(out, "cellvisor-co: 0x2000:00 is not in " + shipped_eds + "; give its TYPE before the VALUE\n");
  std::tie(out, rc) = cotest::run_command(co + " sdo write 6 6083 0 7 2>&1");
  EXPECT_NE(rc, 0);
  EXPECT_NE(out.find("needs a TYPE"), std::string::npos) << out;
  // A TYPE given is used as it is: the node itself refuses 0 (value range).
  std::tie(out, rc) = cotest::run_command(co + " --eds " + shipped_eds + " sdo write 6 6083 0 u32 0 2>&1");
  EXPECT_EQ(rc, 1);
  EXPECT_NE(out.find("aborted by the node"), std::string::npos) << out;
  std::tie(out, rc) = cotest::run_command(co + " --eds " + shipped_eds + " sdo read 6 6083 0");
  EXPECT_EQ(out, "0x6083:00 profile acceleration = 5000 (0x00001388)\n");

  // TPDO2 remapped while the node is pre-operational, as a configuration tool's DCF asks.
  const std::string text = sim_dcf({{"1017", "200"},
                                    {"1801sub1", "$NODEID+0x280"},
                                    {"1801sub2", "1"},
                                    {"1A01sub0", "2"},
                                    {"1A01sub1", "0x60640020"},
                                    {"1A01sub2", "0x606C0020"}});
  const std::string path = CELLVISOR_BINARY_DIR "/canopen_eds_test_axis.dcf";
  std::ofstream(path) << text;
  const Eds dcf = parse_eds(text, path);
  auto at = [&](std::uint16_t index, std::uint8_t sub) { return path + ":" + std::to_string(dcf.find(index, sub)->parameter_line); };
  std::tie(out, rc) = cotest::run_command(co + " dcf 6 " + path);
  EXPECT_EQ(rc, 0);
  EXPECT_EQ(out, at(0x1017, 0) + ": 0x1017:00 producer heartbeat time = 200 (0x00C8)\n"
                 "0x1801:01 COB-ID = 2147484294 (0x80000286) (disabled while the PDO is set up)\n"
                 "0x1A01:00 number of mapped objects = 0 (0x00) (mapping cleared while it is written)\n" +
                 at(0x1A01, 1) + ": 0x1A01:01 mapped object 1 = 1617166368 (0x60640020)\n" +
                 at(0x1A01, 2) + ": 0x1A01:02 mapped object 2 = 1617690656 (0x606C0020)\n" +
                 at(0x1A01, 0) + ": 0x1A01:00 number of mapped objects = 2 (0x02)\n" +
                 at(0x1801, 2) + ": 0x1801:02 transmission type = 1 (0x01)\n" +
                 at(0x1801, 1) + ": 0x1801:01 COB-ID = 646 (0x00000286)\n"
                 "node 6: 8 values written from " + path + "\n");
  std::tie(out, rc) = cotest::run_command(co + " pdo show 6");
  EXPECT_EQ(rc, 0);
  EXPECT_NE(out.find("TPDO2: COB-ID 0x286 enabled, type 1, inhibit 0 us, event timer 0 ms, maps 6064:00/32 606C:00/32\n"),
            std::string::npos)
      << out;
  std::tie(out, rc) = cotest::run_command(co + " --eds " + shipped_eds + " sdo read 6 1017 0");
  EXPECT_EQ(out, "0x1017:00 producer heartbeat time = 200 (0x00C8)\n");
}
#endif
