// cellvisor-co: a command-line CANopen tool for bringing up drives and modules.
#include <CLI/CLI.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/signal_set.hpp>
#include <cellvisor/can/bus.hpp>
#include <cellvisor/canopen/cia402_drive.hpp>
#include <cellvisor/canopen/eds.hpp>
#include <cellvisor/canopen/master.hpp>
#include <cellvisor/canopen/pdo.hpp>
#include <cellvisor/clocks.hpp>
#include <cstdio>
#include <iostream>
#include <map>
#include <memory>
#include <optional>
#include <sstream>

using namespace cellvisor;
using namespace cellvisor::canopen;

namespace {

struct Tool {
  boost::asio::io_context io;
  RealClock clock;
  std::unique_ptr<can::Bus> bus;
  std::unique_ptr<Master> master;
  int exit_code = 0;

  void fail(const std::string& message) {
    std::cerr << "cellvisor-co: " << message << "\n";
    exit_code = 1;
    io.stop();
  }
  void finish() { io.stop(); }
  // Done handler that prints a failure in words and ends the run.
  DoneHandler done_or_fail(std::function<void()> then) {
    return [this, then = std::move(then)](const Status& s) {
      if (!s) return fail(s.message + " [" + s.code + "]");
      then();
    };
  }
};

std::uint64_t parse_number(const std::string& text, const char* what) {
  try {
    std::size_t used = 0;
    const auto v = std::stoll(text, &used, 0);
    if (used != text.size()) throw std::invalid_argument("trailing characters");
    return std::uint64_t(v);
  } catch (const std::exception&) {
    throw CLI::ValidationError(what, "\"" + text + "\" is not a number");
  }
}

// Indices and sub-indices are hexadecimal, with or without 0x, as CANopen documents write them.
std::uint32_t parse_hex(const std::string& text, const char* what, std::uint32_t max) {
  try {
    std::size_t used = 0;
    const auto v = std::stoul(text, &used, 16);
    if (used != text.size() || v > max) throw std::invalid_argument("range");
    return std::uint32_t(v);
  } catch (const std::exception&) {
    throw CLI::ValidationError(what, "\"" + text + "\" is not a hexadecimal number up to " + std::to_string(max));
  }
}

struct TypeInfo {
  std::size_t size;  // 0: string / raw
  bool is_signed;
  bool text;
};
const std::map<std::string, TypeInfo>& types() {
  static const std::map<std::string, TypeInfo> t = {
      {"u8", {1, false, false}},  {"u16", {2, false, false}}, {"u32", {4, false, false}}, {"u64", {8, false, false}},
      {"i8", {1, true, false}},   {"i16", {2, true, false}},  {"i32", {4, true, false}},  {"i64", {8, true, false}},
      {"string", {0, false, true}}, {"hex", {0, false, false}},
  };
  return t;
}

std::string hex_bytes(const std::vector<std::uint8_t>& d) {
  std::string s;
  char b[4];
  for (auto x : d) {
    std::snprintf(b, sizeof b, "%02X", x);
    s += b;
  }
  return s;
}

std::string format_value(const std::vector<std::uint8_t>& d, const std::string& type) {
  const auto& t = types().at(type);
  if (t.text) return "\"" + std::string(d.begin(), d.end()) + "\"";
  if (t.size == 0) {
    if (d.size() <= 8 && !d.empty()) {
      char b[32];
      std::snprintf(b, sizeof b, " (0x%llX = %llu)", static_cast<unsigned long long>(from_le(d)),
                    static_cast<unsigned long long>(from_le(d)));
      return hex_bytes(d) + b;
    }
    return hex_bytes(d);
  }
  if (d.size() != t.size)
    return hex_bytes(d) + " (" + std::to_string(d.size()) + " bytes, not a " + type + ")";
  const auto raw = from_le(d);
  if (t.is_signed) return std::to_string(sign_extend(raw, unsigned(t.size * 8)));
  char b[32];
  std::snprintf(b, sizeof b, "%llu (0x%0*llX)", static_cast<unsigned long long>(raw), int(t.size * 2),
                static_cast<unsigned long long>(raw));
  return b;
}

std::vector<std::uint8_t> encode_value(const std::string& text, const std::string& type) {
  const auto& t = types().at(type);
  if (t.text) return {text.begin(), text.end()};
  if (t.size == 0) {
    if (text.size() % 2) throw CLI::ValidationError("VALUE", "hex data needs an even number of digits");
    std::vector<std::uint8_t> out;
    for (std::size_t i = 0; i < text.size(); i += 2) out.push_back(std::uint8_t(parse_hex(text.substr(i, 2), "VALUE", 0xFF)));
    return out;
  }
  return le_bytes(parse_number(text, "VALUE"), t.size);
}

// Runs `then` once the bus is up. The commands' handlers refer to what `then` captured, so it is
// called in place (not a copy that would be gone when this returns) or kept by the bus's handler.
// The tool's TYPE for an EDS data type: integers by size and sign, strings as text, the rest as hex.
std::string type_for(const EdsEntry& e) {
  const auto& t = e.type();
  switch (t.kind) {
    case EdsDataType::Kind::boolean: return "u8";
    case EdsDataType::Kind::visible_string: return "string";
    case EdsDataType::Kind::integer:
      if (t.size == 1 || t.size == 2 || t.size == 4 || t.size == 8)
        return (t.is_signed ? "i" : "u") + std::to_string(t.size * 8);
      return "hex";
    default: return "hex";
  }
}

void wait_for_bus(Tool& tool, const std::function<void()>& then) {
  if (tool.bus->state() == can::BusState::active) return then();
  auto started = std::make_shared<bool>(false);
  tool.bus->on_state([started, then](can::BusState s, const std::string&) {
    if (s == can::BusState::active && !*started) {
      *started = true;
      then();
    }
  });
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"cellvisor-co: a CANopen tool (scan, NMT, SDO, PDO, CiA 402 drives, traffic dump)"};
  app.require_subcommand(1);
  std::string uri;
  int timeout_ms = 1000;
  int master_id = 0x7F;
  std::string log_file;
  app.add_option("--bus", uri, "bus URI: virtual:NAME, socketcan:IFNAME or socketcand:HOST:PORT/BUS")->required();
  app.add_option("--timeout", timeout_ms, "SDO timeout in ms")->capture_default_str();
  app.add_option("--master-id", master_id, "the master's node id for its heartbeat")->capture_default_str();
  app.add_option("--can-log", log_file, "write every frame to FILE in candump log format");
  std::string eds_file;
  app.add_option("--eds", eds_file, "EDS or DCF of the node: sdo read takes the type and name of each object from it");

  auto* scan = app.add_subcommand("scan", "list the nodes that answer, with their identity");
  int scan_ms = 300;
  scan->add_option("--wait", scan_ms, "how long to wait for answers, ms")->capture_default_str();

  auto* nmt = app.add_subcommand("nmt", "send an NMT command");
  std::string nmt_cmd;
  int nmt_node = 0;
  nmt->add_option("COMMAND", nmt_cmd, "start, stop, preop, reset, reset-comm")
      ->required()
      ->check(CLI::IsMember({"start", "stop", "preop", "reset", "reset-comm"}));
  nmt->add_option("NODE", nmt_node, "node id, 0 for all")->required()->check(CLI::Range(0, 127));

  auto* sdo = app.add_subcommand("sdo", "read or write an object by SDO");
  sdo->require_subcommand(1);
  auto* sdo_read = sdo->add_subcommand("read", "NODE INDEX SUB [TYPE]");
  auto* sdo_write = sdo->add_subcommand("write", "NODE INDEX SUB [TYPE] VALUE");
  int sdo_node = 0;
  std::string sdo_index, sdo_sub, sdo_type = "hex";
  std::vector<std::string> type_names;
  for (const auto& [k, v] : types()) type_names.push_back(k);
  for (auto* c : {sdo_read, sdo_write}) {
    c->add_option("NODE", sdo_node, "node id")->required()->check(CLI::Range(1, 127));
    c->add_option("INDEX", sdo_index, "object index, hexadecimal")->required();
    c->add_option("SUB", sdo_sub, "sub-index, hexadecimal")->required();
  }
  auto* read_type = sdo_read->add_option("TYPE", sdo_type, "u8 u16 u32 u64 i8 i16 i32 i64 string hex (default: from --eds, else hex)")
                        ->check(CLI::IsMember(type_names));
  std::vector<std::string> write_args;
  sdo_write
      ->add_option("[TYPE] VALUE", write_args,
                   "TYPE u8 u16 u32 u64 i8 i16 i32 i64 string hex (default: from --eds, which also checks the "
                   "value against the object's range and limits); VALUE: numbers decimal or 0x hex")
      ->required()
      ->expected(1, 2);

  auto* pdo = app.add_subcommand("pdo", "show PDO parameters");
  pdo->require_subcommand(1);
  auto* pdo_show = pdo->add_subcommand("show", "NODE: the communication and mapping parameters of every PDO");
  int pdo_node = 0;
  pdo_show->add_option("NODE", pdo_node, "node id")->required()->check(CLI::Range(1, 127));

  auto* drive = app.add_subcommand("drive", "CiA 402: NODE enable|disable|fault-reset|state|move-pp POSITION");
  int drive_node = 0;
  std::string drive_cmd;
  std::string drive_pos;
  std::uint32_t drive_velocity = 0;
  drive->add_option("NODE", drive_node, "node id")->required()->check(CLI::Range(1, 127));
  drive->add_option("COMMAND", drive_cmd, "enable, disable, fault-reset, state, move-pp")
      ->required()
      ->check(CLI::IsMember({"enable", "disable", "fault-reset", "state", "move-pp"}));
  drive->add_option("POSITION", drive_pos, "target of move-pp, increments");
  drive->add_option("--velocity", drive_velocity, "profile velocity of move-pp, increments/s (0: the drive's)");

  auto* dcf = app.add_subcommand("dcf", "NODE FILE: write the ParameterValues of a DCF by SDO, stopping at the first refusal");
  int dcf_node = 0;
  std::string dcf_file;
  dcf->add_option("NODE", dcf_node, "node id ($NODEID in the file)")->required()->check(CLI::Range(1, 127));
  dcf->add_option("FILE", dcf_file, "the DCF")->required();

  auto* dump = app.add_subcommand("dump", "decoded live traffic");
  double dump_seconds = 0;
  dump->add_option("--seconds", dump_seconds, "stop after SECONDS (0: until interrupted)");

  CLI11_PARSE(app, argc, argv);

  std::optional<Eds> eds, dcf_data;
  try {
    if (!eds_file.empty()) eds = read_eds(eds_file);
    if (dcf->parsed()) dcf_data = read_eds(dcf_file);
  } catch (const EdsError& e) {
    std::cerr << "cellvisor-co: " << e.what() << "\n";
    return 1;
  }

  Tool tool;
  can::BusOptions bo;
  bo.log_file = log_file;
  try {
    tool.bus = can::open_bus(uri, tool.io.get_executor(), tool.clock, bo);
    MasterOptions mo;
    mo.node_id = NodeId(master_id);
    mo.sdo_timeout = std::chrono::milliseconds(timeout_ms);
    tool.master = std::make_unique<Master>(*tool.bus, tool.clock, tool.io.get_executor(), mo);
  } catch (const std::exception& e) {
    std::cerr << "cellvisor-co: " << e.what() << "\n";
    return 1;
  }
  auto& m = *tool.master;
  std::unique_ptr<Cia402Drive> cia;
  Timer stop_timer(tool.clock, tool.io.get_executor());
  std::function<void()> run;

  try {
    if (scan->parsed()) {
      run = [&] {
        auto found = std::make_shared<std::map<int, std::string>>();
        auto pending = std::make_shared<int>(0);
        for (int n = 1; n <= 127; ++n) {
          if (n == master_id) continue;
          m.set_sdo_timeout(NodeId(n), std::chrono::milliseconds(scan_ms));
          ++*pending;
          m.sdo_read(NodeId(n), 0x1000, 0, [&, n, found, pending](const Status& s, std::uint64_t type) {
            if (!s) {
              if (--*pending == 0) tool.finish();
              return;
            }
            char buf[64];
            std::snprintf(buf, sizeof buf, "node %d: device type 0x%08llX", n, static_cast<unsigned long long>(type));
            (*found)[n] = buf;
            m.set_sdo_timeout(NodeId(n), std::chrono::milliseconds(timeout_ms));
            auto ids = std::make_shared<std::vector<std::uint64_t>>();
            for (std::uint8_t sub = 1; sub <= 4; ++sub)
              m.sdo_read(NodeId(n), 0x1018, sub, [ids](const Status& st, std::uint64_t v) {
                ids->push_back(st ? v : ~0ull);
              });
            m.sdo_upload(NodeId(n), 0x1008, 0, [&, n, found, pending, ids](const Status& st, std::vector<std::uint8_t> name) {
              std::string line = (*found)[n];
              const char* labels[] = {"vendor", "product", "revision", "serial"};
              for (std::size_t i = 0; i < ids->size() && i < 4; ++i) {
                char b[48];
                if ((*ids)[i] == ~0ull) std::snprintf(b, sizeof b, ", %s ?", labels[i]);
                else std::snprintf(b, sizeof b, ", %s 0x%08llX", labels[i], static_cast<unsigned long long>((*ids)[i]));
                line += b;
              }
              if (st) line += ", name \"" + std::string(name.begin(), name.end()) + "\"";
              std::cout << line << "\n";
              if (--*pending == 0) tool.finish();
            });
          });
        }
      };
    } else if (nmt->parsed()) {
      run = [&] {
        const std::map<std::string, NmtCommand> cmds = {{"start", NmtCommand::start},
                                                        {"stop", NmtCommand::stop},
                                                        {"preop", NmtCommand::enter_preoperational},
                                                        {"reset", NmtCommand::reset_node},
                                                        {"reset-comm", NmtCommand::reset_communication}};
        const auto c = cmds.at(nmt_cmd);
        if ((c == NmtCommand::reset_node || c == NmtCommand::reset_communication) && nmt_node != 0) {
          m.wait_boot(NodeId(nmt_node), tool.done_or_fail([&] {
            std::cout << "node " << nmt_node << ": boot-up after " << nmt_cmd << "\n";
            tool.finish();
          }), std::chrono::seconds(5));
          m.nmt(c, NodeId(nmt_node));
          return;
        }
        m.nmt(c, NodeId(nmt_node));
        // Let the frame leave before the process ends.
        stop_timer.start_after(std::chrono::milliseconds(50), [&] { tool.finish(); });
      };
    } else if (sdo_read->parsed() || sdo_write->parsed()) {
      const auto index = std::uint16_t(parse_hex(sdo_index, "INDEX", 0xFFFF));
      const auto sub = std::uint8_t(parse_hex(sdo_sub, "SUB", 0xFF));
      if (sdo_read->parsed()) {
        std::string label;
        if (eds) {
          if (const auto* e = eds->find(index, sub)) {
            label = " " + e->name;
            if (read_type->count() == 0) sdo_type = type_for(*e);
          } else {
            std::cerr << "cellvisor-co: " << object_name(index, sub) << " is not in " << eds->file << "; read as "
                      << sdo_type << "\n";
          }
        }
        run = [&, index, sub, label] {
          m.sdo_upload(NodeId(sdo_node), index, sub, [&, label](const Status& s, std::vector<std::uint8_t> d) {
            if (!s) return tool.fail(s.message + " [" + s.code + "]");
            std::cout << object_name(index, sub) << label << " = " << format_value(d, sdo_type) << "\n";
            tool.finish();
          });
        };
      } else {
        std::vector<std::uint8_t> data;
        const EdsEntry* entry = eds ? eds->find(index, sub) : nullptr;
        if (write_args.size() == 2) {
          if (!types().count(write_args[0]))
            throw CLI::ValidationError("TYPE", write_args[0] + " is not one of u8 u16 u32 u64 i8 i16 i32 i64 string hex");
          data = encode_value(write_args[1], write_args[0]);
        } else if (!eds) {
          throw CLI::ValidationError("TYPE", "sdo write needs a TYPE before the VALUE, or --eds to take it from");
        } else if (!entry) {
          std::cerr << "cellvisor-co: " << object_name(index, sub) << " is not in " << eds->file
                    << "; give its TYPE before the VALUE\n";
          return 2;
        } else if (!entry->writable()) {
          std::cerr << "cellvisor-co: " << object_name(index, sub) << " " << entry->name << " is " << entry->access_type
                    << " in " << eds->file << "; not written\n";
          return 2;
        } else {
          try {
            data = encode_value(*eds, *entry, write_args[0], 0, NodeId(sdo_node));
          } catch (const EdsError& e) {
            std::cerr << "cellvisor-co: " << e.what() << "\n";
            return 2;
          }
        }
        run = [&, index, sub, data] {
          m.sdo_download(NodeId(sdo_node), index, sub, data, tool.done_or_fail([&, index, sub] {
            std::cout << object_name(index, sub) << " written\n";
            tool.finish();
          }));
        };
      }
    } else if (pdo_show->parsed()) {
      run = [&] {
        auto next = std::make_shared<std::function<void(int)>>();
        // The step holds itself weakly (the pending read holds it strongly), so no cycle outlives the run.
        *next = [&, weak = std::weak_ptr<std::function<void(int)>>(next)](int i) {
          if (i == 8) return tool.finish();
          auto self = weak.lock();
          if (!self) return;
          const bool transmit = i >= 4;
          const int number = i % 4 + 1;
          m.read_pdo(NodeId(pdo_node), transmit, number, [&, self, i, transmit, number](const Status& s, PdoConfig c) {
            std::ostringstream line;
            line << (transmit ? "TPDO" : "RPDO") << number << ": ";
            if (!s) {
              line << "unreadable: " << s.message;
            } else {
              char b[96];
              std::snprintf(b, sizeof b, "COB-ID 0x%03X %s, type %u", c.cob_id, c.enabled ? "enabled" : "disabled",
                            unsigned(c.transmission_type));
              line << b;
              if (transmit) line << ", inhibit " << c.inhibit_100us * 100 << " us, event timer " << c.event_timer_ms << " ms";
              line << ", maps " << c.mapping.to_string();
            }
            std::cout << line.str() << "\n";
            (*self)(i + 1);
          });
        };
        (*next)(0);
      };
    } else if (drive->parsed()) {
      const auto node = NodeId(drive_node);
      if (drive_cmd == "move-pp" && drive_pos.empty()) throw CLI::ValidationError("POSITION", "move-pp needs a POSITION");
      const auto target = drive_cmd == "move-pp" ? std::int32_t(parse_number(drive_pos, "POSITION")) : 0;
      if (drive_cmd == "state") {
        run = [&, node] {
          auto values = std::make_shared<std::vector<std::uint64_t>>();
          auto report = [&, values] {
            const auto sw = std::uint16_t((*values)[0]);
            char b[160];
            std::snprintf(b, sizeof b, "node %d: %s (statusword 0x%04X), mode %d (%s), position %d, error code 0x%04X",
                          int(node), cia402::to_string(cia402::decode_statusword(sw)), sw,
                          int(std::int8_t((*values)[1])), cia402::to_string(cia402::Mode(std::int8_t((*values)[1]))),
                          std::int32_t(std::uint32_t((*values)[2])), unsigned((*values)[3]));
            std::cout << b << "\n";
            tool.finish();
          };
          const std::uint16_t objs[] = {cia402::obj::statusword, cia402::obj::modes_display,
                                        cia402::obj::position_actual, cia402::obj::error_code};
          for (std::size_t i = 0; i < 4; ++i)
            m.sdo_read(node, objs[i], 0, [&, values, report, i](const Status& s, std::uint64_t v) {
              if (!s) return tool.fail(s.message + " [" + s.code + "]");
              values->push_back(v);
              if (i == 3) report();
            });
        };
      } else {
        Cia402Options o;
        o.name = "node " + std::to_string(drive_node);
        o.master_heartbeat_timeout_ms = 0;  // the tool exits: the drive must not fault for its heartbeat
        o.heartbeat_timeout_ms = 0;
        o.sdo_timeout = std::chrono::milliseconds(timeout_ms);
        if (eds) o.eds = std::make_shared<const Eds>(*eds);
        cia = std::make_unique<Cia402Drive>(m, node, o);
        run = [&, target] {
          cia->configure(tool.done_or_fail([&, target] {
            std::cout << cia->name() << ": feedback " << cia->feedback_plan() << "\n";
            auto report = [&](const char* what) {
              return tool.done_or_fail([&, what] {
                std::cout << cia->name() << ": " << what << ", " << cia402::to_string(cia->state()) << ", position "
                          << cia->position() << "\n";
                tool.finish();
              });
            };
            if (drive_cmd == "enable") cia->enable(report("enabled"));
            else if (drive_cmd == "disable") cia->disable(report("disabled"));
            else if (drive_cmd == "fault-reset") cia->fault_reset(report("fault reset"));
            else cia->move_pp(target, drive_velocity, report("target reached"));
          }));
        };
      }
    } else if (dcf->parsed()) {
      const auto node = NodeId(dcf_node);
      std::vector<DcfWrite> writes;
      try {
        writes = dcf_writes(*dcf_data, node);
      } catch (const EdsError& e) {
        std::cerr << "cellvisor-co: " << e.what() << "\n";
        return 1;
      }
      if (dcf_data->commissioning && dcf_data->commissioning->node_id && *dcf_data->commissioning->node_id != node)
        std::cerr << "cellvisor-co: " << dcf_data->where(dcf_data->commissioning->line) << ": the DCF is for node "
                  << int(*dcf_data->commissioning->node_id) << "; writing it to node " << int(node) << "\n";
      run = [&, node, writes] {
        download_dcf(m, node, *dcf_data, writes, [&](const DcfWrite& w) {
          std::string line = w.line ? dcf_data->where(w.line) + ": " : std::string();
          line += object_name(w.index, w.sub) + " " + w.entry->name + " = " + format_value(w.data, type_for(*w.entry));
          if (!w.note.empty()) line += " (" + w.note + ")";
          std::cout << line << "\n";
        }, tool.done_or_fail([&, node, count = writes.size()] {
          std::cout << "node " << int(node) << ": " << count << " value" << (count == 1 ? "" : "s") << " written from "
                    << dcf_data->file << "\n";
          tool.finish();
        }));
      };
    } else if (dump->parsed()) {
      run = [&] {
        m.on_frame([&](const can::Frame& f) {
          const double t = to_seconds(tool.clock.now());
          std::printf("(%.6f) %-26s %s\n", t, can::to_string(f).c_str(), describe(f).c_str());
          std::fflush(stdout);
        });
        if (dump_seconds > 0) stop_timer.start_after(from_seconds(dump_seconds), [&] { tool.finish(); });
      };
    }
  } catch (const CLI::Error& e) {
    return app.exit(e);
  }

  boost::asio::signal_set signals(tool.io, SIGINT, SIGTERM);
  signals.async_wait([&](const boost::system::error_code& ec, int) {
    if (!ec) tool.finish();
  });
  wait_for_bus(tool, run);
  tool.io.run();
  return tool.exit_code;
}
