// cellvisord: loads a cell, brings its devices up and runs its net under PackML.
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <CLI/CLI.hpp>
#include <boost/asio/signal_set.hpp>
#include <cellvisor/clocks.hpp>
#include <cellvisor/files.hpp>
#include <cellvisor/petri/pnml.hpp>
#include <cellvisor/server/api/server.hpp>
#include <cellvisor/server/api/tokens.hpp>
#include <cellvisor/server/bus/cell_bus.hpp>
#include <cellvisor/server/bus/line.hpp>
#include <cellvisor/server/cell.hpp>
#include <cellvisor/server/devhost/link.hpp>
#include <cellvisor/server/journal.hpp>
#include <cellvisor/server/plugin_registry.hpp>
#include <cellvisor/server/supervisor.hpp>
#include <cmath>
#include <fstream>
#include <iostream>

#include "check.hpp"
#include "describe.hpp"
#include "progress.hpp"
#include "reload.hpp"
#include "tokens_file.hpp"

namespace {

using namespace cellvisor;
using namespace cellvisor::server;

// The exit codes, as docs/cellvisord.md lists them. kBadCell is anything about the cell: the cell
// file or a file it names (PNML, assembly, catalog) missing, unreadable, not a regular file, too
// large, invalid, or the net unsound. kStartup is anything else cellvisord needs to start (the
// tokens file, the API's address, TLS files, the journal, the event log, --export-pnml's file).
// kBadUsage is the command line itself.
enum Exit { kOk = 0, kRunFailed = 1, kBadCell = 2, kStartup = 3, kBadUsage = 64 };

void print_diagnostics(const std::vector<Diagnostic>& ds) {
  for (const auto& d : ds) std::cerr << "error: " << d.to_string() << "\n";
  std::cerr << ds.size() << (ds.size() == 1 ? " error" : " errors") << " in "
            << (ds.empty() ? "" : ds.front().file) << "\n";
}

// What a run was started with, so a restart can tell whether it resumes the same cell: the
// cell file's bytes and the --param and --set values given.
std::string cell_hash(const std::string& file, const ParameterOverrides& params,
                      const CellPatches& patches) {
  std::string text;
  try {
    text = read_input_file(file);
  } catch (const std::exception&) {
  }
  Json extra = {{"params", params}, {"set", Json::array()}};
  for (const auto& [ptr, value] : patches) extra["set"].push_back({ptr, value});
  return api::sha256_hex(text + "\n" + extra.dump());
}

std::string endpoint_text(const boost::asio::ip::tcp::endpoint& ep) {
  const std::string a = ep.address().to_string();
  return (ep.address().is_v6() ? "[" + a + "]" : a) + ":" + std::to_string(ep.port());
}

// share/cellvisor/web beside the program's prefix, as installed and as in the build tree.
std::filesystem::path default_web_root() {
  std::error_code ec;
  const auto exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (ec) return {};
  return exe.parent_path().parent_path() / CELLVISOR_WEB_REL_DIR;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "cellvisord: the supervisor of a reconfigurable robotic workcell.\n"
      "Loads CELL.json, brings its devices up and runs its task net under PackML states."};
  app.set_version_flag("--version", std::string("cellvisord ") + CELLVISOR_VERSION +
                                        " (plugin ABI " + std::to_string(kPluginAbiVersion) + ")");
  std::string cell_path;
  bool check = false, virtual_time = false, autostart = false, exit_when_complete = false,
       progress = false;
  std::vector<std::string> plugin_paths, params, sets;
  std::string log_level = "info", summary_json, event_log;
  bool json_report = false, allow_unsound = false;
  std::string export_pnml, mcc_properties;
  CheckLimits limits;
  bool describe_plugins = false;
  app.add_option("cell", cell_path,
                 "The cell file (JSON), or with --check a bare PNML net (.pnml)");
  app.add_flag("--describe-plugins", describe_plugins,
               "Print each loaded device type's settings schema and instructions (with --json as "
               "JSON) and exit; no cell file needed");
  app.add_flag("--check", check,
               "Validate the cell (schema, plugins, devices, bindings), analyse its net, print the "
               "report and exit");
  app.add_flag("--json", json_report, "With --check: print the report as JSON");
  app.add_option("--properties", mcc_properties,
                 "With --check NET.pnml: a Model Checking Contest property file (XML) to answer");
  app.add_flag("--allow-unsound", allow_unsound,
               "Run a cell even if its net can deadlock, is unbounded or breaks a stated property");
  app.add_option("--analysis-max-states", limits.max_states, "States the net analysis may explore")
      ->capture_default_str();
  app.add_option("--analysis-max-seconds", limits.max_seconds, "Seconds the net analysis may take")
      ->capture_default_str();
  app.add_flag("--analysis-reduction", limits.reduction,
               "Explore a stubborn-set reduced state space");
  app.add_option("--export-pnml", export_pnml,
                 "Write the cell's net as PNML to this file and exit");
  app.add_flag("--virtual-time", virtual_time,
               "Run as a discrete-event simulation: simulated devices finish in virtual time");
  app.add_flag("--autostart", autostart, "Issue Start once the devices are active");
  double watchdog_s = 2.0;
  app.add_option("--watchdog", watchdog_s,
                 "Seconds a call into a device may run before the device is faulted and abandoned")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  bool isolate_plugins = false;
  int dds_domain = 0;
  double host_lease_s = 1.0;
  std::string devhost_program, devhost_log_dir;
  app.add_flag("--isolate-plugins", isolate_plugins,
               "Run every device without a \"host\" of its own in a cellvisor-devhost process "
               "that cellvisord starts and supervises (as \"host\": \"process\")");
  app.add_option("--dds-domain", dds_domain,
                 "The DDS domain of the device hosts and of --dds (0 to 232)")
      ->check(CLI::Range(0, 232))
      ->capture_default_str();
  bool dds_publish = false;
  bus::CellBusOptions bus_options;
  app.add_flag("--dds", dds_publish,
               "Publish the cell on DDS: state and mode, steps, devices and joint states under "
               "ROS 2 names (rt/<cell>/state, rt/<cell>/<device>/joint_states; "
               "docs/distributed.md)");
  std::string dds_profile;
  app.add_option("--dds-profile", dds_profile,
                 "A Fast DDS XML profiles file whose default participant profile (transports, "
                 "discovery, DDS Security) every DDS participant of cellvisord and of the device "
                 "hosts it starts takes");
  app.add_option("--dds-joint-rate", bus_options.joint_rate_hz,
                 "Joint-state samples per second and robot with --dds")
      ->check(CLI::Range(0.1, 1000.0))
      ->capture_default_str();
  app.add_option("--dds-status-rate", bus_options.status_rate_hz,
                 "Device status samples per second and device with --dds")
      ->check(CLI::Range(0.1, 1000.0))
      ->capture_default_str();
  app.add_option("--host-lease", host_lease_s,
                 "Seconds of silence after which a device host is lost (the device faults with "
                 "host_lost)")
      ->check(CLI::Range(0.1, 60.0))
      ->capture_default_str();
  app.add_option("--devhost", devhost_program,
                 "The cellvisor-devhost program for process hosts (default: beside cellvisord)");
  app.add_option("--devhost-log-dir", devhost_log_dir,
                 "A folder where each process host keeps its record of instructions "
                 "(DEVICE.log)");
  app.add_flag("--exit-when-complete", exit_when_complete,
               "Exit 0 when the cell reaches Complete, 1 if it ends Held or Aborted");
  app.add_flag("--progress", progress,
               "Print one line per step and state change on stdout, and a summary");
  // Repeatable options take one value per occurrence, so a cell path after them stays positional.
  app.add_option("--plugin-path", plugin_paths,
                 "Another directory to load plugins from (repeatable)")
      ->allow_extra_args(false);
  app.add_option("--param", params, "Set a cell parameter, NAME=VALUE (repeatable)")
      ->allow_extra_args(false);
  app.add_option("--set", sets,
                 "Set a value in the cell before it is checked, /JSON/POINTER=JSON (repeatable), "
                 "e.g. --set '/devices/robotB/instructions/mill/fail_on=[2]'")
      ->allow_extra_args(false);
  app.add_option("--summary-json", summary_json,
                 "Write the run's statistics as JSON to this file at exit");
  app.add_option("--event-log", event_log, "Append every event as one JSON line to this file");
  std::string journal_file, journal_sync = "normal";
  std::size_t journal_keep_runs = 0;
  app.add_option("--journal", journal_file,
                 "Record every event in this SQLite file before anyone sees it, one run per start; "
                 "journal.query reads it (off by default; see docs/journal.md)");
  app.add_option("--journal-sync", journal_sync,
                 "normal: survives a crash of cellvisord; full: also a power cut, slower")
      ->check(CLI::IsMember({"normal", "full"}))
      ->capture_default_str();
  app.add_option("--journal-keep-runs", journal_keep_runs,
                 "Keep only the newest N runs in the journal (0: all)")
      ->capture_default_str();
  std::uint64_t snapshot_every = SupervisorOptions{}.snapshot_every;
  app.add_option("--snapshot-every", snapshot_every,
                 "Record the run's whole state in the journal at least every N events, so a "
                 "resume replays at most N events (state changes always take one)")
      ->check(CLI::Range(std::uint64_t{1}, std::uint64_t{1000000}))
      ->capture_default_str();
  bool new_run = false;
  app.add_flag("--new-run", new_run,
               "With --journal: begin a new run even if the journal's last run did not end (it is "
               "recorded as abandoned) instead of resuming it");
  app.add_option("--log-level", log_level, "trace, debug, info, warn, error or off")
      ->check(CLI::IsMember({"trace", "debug", "info", "warn", "error", "off"}));
  api::ApiOptions api_options;
  std::string tokens_file;
  bool no_api = false;
  long long idle_s = api_options.idle_timeout.count();
  double line_s = api_options.line_timeout.count() / 1000.0,
         login_s = api_options.login_timeout.count() / 1000.0;
  app.add_option("--listen", api_options.listen,
                 "Serve the control API on HOST:PORT (repeatable; [::1]:PORT for IPv6, "
                 "port 0 picks one)")
      ->default_str("127.0.0.1:7450")
      ->allow_extra_args(false);
  app.add_flag("--no-api", no_api, "Do not serve the control API");
  app.add_option(
         "--http", api_options.http_listen,
         "Serve the web dashboard and the API as a WebSocket at /api on HOST:PORT (repeatable; "
         "none by default; port 0 picks one)")
      ->allow_extra_args(false);
  std::string web_root;
  app.add_option("--web-root", web_root,
                 "The dashboard's files (default: share/cellvisor/web of the install prefix)");
  app.add_option("--tokens", tokens_file,
                 "Tokens file: one 'ROLE SHA256HEX [LABEL]' per line (see docs/api.md)");
  app.add_flag("--allow-anonymous-observer", api_options.allow_anonymous_observer,
               "Let connections without a token read and subscribe");
  app.add_option("--tls-cert", api_options.tls_cert,
                 "PEM certificate chain: serve the API over TLS only");
  app.add_option("--tls-key", api_options.tls_key, "PEM private key of --tls-cert");
  app.add_option("--max-line-bytes", api_options.max_line_bytes, "Longest request line accepted")
      ->capture_default_str();
  app.add_option("--max-connections", api_options.max_connections, "Most API connections at once")
      ->capture_default_str();
  app.add_option("--max-connections-per-address", api_options.max_connections_per_address,
                 "Most API connections at once from one IP address (0: no limit)")
      ->capture_default_str();
  app.add_option("--reserved-connections", api_options.reserved_connections,
                 "Connections let in past the limits when their first line is a session.login that "
                 "succeeds")
      ->capture_default_str();
  app.add_option("--line-timeout", line_s,
                 "Seconds to finish a request line once begun (0: no limit)")
      ->check(CLI::Range(0.0, 86400.0))
      ->capture_default_str();
  app.add_option("--login-timeout", login_s,
                 "Seconds after connecting by which a connection must have logged in (0: no limit)")
      ->check(CLI::Range(0.0, 86400.0))
      ->capture_default_str();
  app.add_option("--idle-timeout", idle_s,
                 "Seconds without a request before a connection is closed (0: never)")
      ->capture_default_str();
  app.add_option("--event-queue", api_options.event_queue_limit,
                 "Event notifications queued per connection before it lags")
      ->capture_default_str();
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? kOk : kBadUsage;
  }

  if (cell_path.empty() && !describe_plugins) {
    std::cerr << "cellvisord: a cell file is required\nRun with --help for more information.\n";
    return kBadUsage;
  }

  auto logger = spdlog::stderr_color_mt("cellvisord");
  spdlog::set_default_logger(logger);
  spdlog::set_pattern("[%H:%M:%S.%e] [%^%l%$] %v");
  spdlog::set_level(spdlog::level::from_str(log_level));

  limits.progress = !json_report;
  if (!dds_profile.empty()) {
    try {
      devhost::use_dds_profile(dds_profile);
    } catch (const std::exception& e) {
      std::cerr << "cellvisord: --dds-profile: " << e.what() << "\n";
      return kStartup;
    }
  }

  // A bare P/T net: analysed on its own, no devices.
  if (check && std::filesystem::path(cell_path).extension() == ".pnml") {
    try {
      const petri::Net net = petri::read_pnml(read_input_file(cell_path));
      if (!mcc_properties.empty()) {
        for (const auto& line : check_mcc_properties(net, mcc_properties, limits))
          std::cout << line << "\n";
        return kOk;
      }
      const auto report = analyse_net(net, {}, limits);
      if (json_report) {
        Json j = report.to_json();
        j["file"] = cell_path;
        std::cout << j.dump(2) << "\n";
      } else {
        std::cout << cell_path << ": " << net.place_count() << " places, " << net.transition_count()
                  << " transitions\n"
                  << report.to_text();
      }
      return kOk;
    } catch (const InputFileError& e) {
      std::cerr << "error: " << e.what() << "\n";
      return kBadCell;
    } catch (const std::exception& e) {
      std::cerr << "error: " << cell_path << ": " << e.what() << "\n";
      return kBadCell;
    }
  }

  if (!mcc_properties.empty()) {
    std::cerr << "cellvisord: --properties needs --check and a .pnml net (a cell file states its "
                 "properties in \"properties\")\n";
    return kBadUsage;
  }
  ParameterOverrides overrides;
  for (const auto& p : params) {
    auto eq = p.find('=');
    try {
      if (eq == std::string::npos) throw std::invalid_argument(p);
      std::size_t used = 0;
      const long long v = std::stoll(p.substr(eq + 1), &used);
      if (used != p.size() - eq - 1) throw std::invalid_argument(p);
      overrides[p.substr(0, eq)] = v;
    } catch (const std::exception&) {
      std::cerr << "cellvisord: --param " << p << ": expected NAME=INTEGER\n";
      return kBadUsage;
    }
  }

  CellPatches patches;
  for (const auto& p : sets) {
    auto eq = p.find('=');
    try {
      if (eq == std::string::npos || p.empty() || p[0] != '/') throw std::invalid_argument(p);
      patches.emplace_back(p.substr(0, eq), Json::parse(p.substr(eq + 1)));
    } catch (const std::exception&) {
      std::cerr << "cellvisord: --set " << p << ": expected /JSON/POINTER=JSON-VALUE\n";
      return kBadUsage;
    }
  }

  PluginRegistry plugins;
  auto dirs = PluginRegistry::default_directories();
  for (const auto& p : plugin_paths) dirs.emplace_back(p);
  for (const auto& err : plugins.load_directories(dirs)) spdlog::warn("plugin refused: {}", err);
  if (describe_plugins) {
    const Json types = plugins.describe_types();
    std::cout << (json_report ? types.dump(2) + "\n" : describe_types_text(types));
    return kOk;
  }

  std::optional<Cell> cell;
  {
    CellDraft draft = inspect_cell_file(cell_path, overrides, patches);
    if (!draft.diagnostics.empty()) {
      print_diagnostics(every_problem(plugins, std::move(draft)));
      return kBadCell;
    }
    cell = std::move(draft.cell);
  }

  boost::asio::io_context io;
  std::unique_ptr<Clock> clock;
  VirtualClock* vclock = nullptr;
  if (virtual_time) {
    auto v = std::make_unique<VirtualClock>();
    vclock = v.get();
    clock = std::move(v);
  } else {
    clock = std::make_unique<RealClock>();
  }

  if (!tokens_file.empty()) {
    try {
      std::vector<std::string> warnings;
      api_options.tokens = load_tokens_file(tokens_file, warnings);
      for (const auto& w : warnings) spdlog::warn("--tokens {}", w);
    } catch (const std::exception& e) {
      std::cerr << "cellvisord: --tokens " << e.what() << "\n";
      return kStartup;
    }
  }
  api_options.idle_timeout = std::chrono::seconds(idle_s);
  api_options.line_timeout = std::chrono::milliseconds(std::llround(line_s * 1000));
  api_options.login_timeout = std::chrono::milliseconds(std::llround(login_s * 1000));
  api_options.web_root = web_root.empty() ? default_web_root() : std::filesystem::path(web_root);

  std::optional<Journal> journal;           // outlives the supervisor that records into it
  std::optional<UnfinishedRun> unfinished;  // the journal's last run, to be resumed
  // The cell file's DDS domain, unless the command line gives one.
  if (cell->dds.domain && app.count("--dds-domain") == 0) dds_domain = *cell->dds.domain;
  SupervisorOptions sup_options;
  sup_options.watchdog = std::chrono::duration_cast<std::chrono::nanoseconds>(
      std::chrono::duration<double>(watchdog_s));
  sup_options.snapshot_every = snapshot_every;
  sup_options.hosting.isolate_all = isolate_plugins;
  sup_options.hosting.domain = dds_domain;
  sup_options.hosting.lease = std::chrono::milliseconds(std::llround(host_lease_s * 1000));
  sup_options.hosting.log_dir = devhost_log_dir;
  sup_options.hosting.program =
      devhost_program.empty() ? std::filesystem::read_symlink("/proc/self/exe").parent_path() /
                                    "cellvisor-devhost"
                              : std::filesystem::path(devhost_program);
  if (isolate_plugins && virtual_time) {
    std::cerr << "cellvisord: --isolate-plugins runs devices in real time only (their hosts keep "
                 "the wall clock); it cannot be combined with --virtual-time\n";
    return kBadUsage;
  }
  Supervisor sup(io, *clock, plugins, std::move(*cell), sup_options);
  if (auto diags = sup.prepare(); !diags.empty()) {
    print_diagnostics(diags);
    return kBadCell;
  }
  if (!export_pnml.empty()) {
    const auto& c = sup.cell();
    petri::PnmlOptions o;
    o.net_id = c.name;
    o.name = c.name;
    for (petri::PlaceId p = 0; p < c.net.place_count(); ++p)
      if (c.places[p].position)
        o.place_positions[c.net.place(p).name] = {c.places[p].position->first,
                                                  c.places[p].position->second};
    for (petri::TransitionId t = 0; t < c.net.transition_count(); ++t)
      if (c.transitions[t].position)
        o.transition_positions[c.net.transition(t).name] = {c.transitions[t].position->first,
                                                            c.transitions[t].position->second};
    std::ofstream out(export_pnml);
    out << petri::write_pnml(c.net, o);
    if (!out) {
      std::cerr << "cellvisord: cannot write " << export_pnml << "\n";
      return kStartup;
    }
    return kOk;
  }

  const auto report = analyse_cell(sup.cell(), limits);
  sup.set_analysis(report.to_json());
  const std::string unsound = unsoundness(report);
  if (check) {
    const auto& c = sup.cell();
    if (json_report) {
      Json j = {{"file", c.file.string()},
                {"cell", c.name},
                {"valid", true},
                {"sound", unsound.empty()},
                {"analysis", report.to_json()}};
      std::cout << j.dump(2) << "\n";
    } else {
      std::cout << c.file.string() << ": cell \"" << c.name << "\" is valid: " << c.devices.size()
                << " devices, " << c.net.place_count() << " places, " << c.net.transition_count()
                << " transitions\n"
                << report.to_text();
      if (!unsound.empty()) std::cout << "NOT SOUND: " << unsound << "\n";
    }
    return unsound.empty() ? kOk : kBadCell;
  }
  if (!unsound.empty()) {
    if (!allow_unsound) {
      std::cerr << "cellvisord: " << sup.cell().file.string() << ": " << unsound
                << "; refusing to run it (--allow-unsound overrides)\n";
      return kBadCell;
    }
    spdlog::warn("running an unsound cell: {}", unsound);
  }
  if (auto open = unproved(report); !open.empty())
    spdlog::warn("net analysis did not prove {}", open);

  if (!journal_file.empty()) {
    try {
      journal.emplace(journal_file, JournalOptions{journal_sync == "full" ? JournalSync::full
                                                                          : JournalSync::normal});
      if (journal->migrated_from())
        spdlog::info("journal {}: schema version {} changed to {}", journal_file,
                     journal->migrated_from(), Journal::kSchemaVersion);
      const std::string hash = cell_hash(cell_path, overrides, patches);
      std::int64_t run = 0;
      unfinished = journal->unfinished_run();
      if (unfinished && !new_run) {
        const auto& old = unfinished->run;
        if (old.cell_hash != hash) {
          std::cerr
              << "cellvisord: journal " << journal_file << ": run " << old.id << " of " << old.cell
              << " did not end, and it ran "
              << (old.cell_hash.empty()
                      ? "with a cell this cellvisord cannot compare (no cell hash recorded)"
                      : "another cell: the cell file " + old.cell_file +
                            " or its --param/--set values differ (hash " +
                            old.cell_hash.substr(0, 12) + ", now " + hash.substr(0, 12) + ")")
              << "; start it with the cell it ran to resume it, or give --new-run to abandon run "
              << old.id << " and begin a new one\n";
          return kStartup;
        }
        journal->continue_run(old.id);
        run = old.id;
      } else {
        if (unfinished) {
          journal->abandon_run(*unfinished, "cellvisord --new-run");
          spdlog::warn("journal: run {} of {} did not end; it is abandoned (--new-run)",
                       unfinished->run.id, unfinished->run.cell);
          unfinished.reset();
        }
        run =
            journal->begin_run(sup.cell().name, sup.cell().file.string(), CELLVISOR_VERSION, hash);
      }
      if (journal_keep_runs > 0)
        if (auto gone = journal->keep_runs(journal_keep_runs))
          spdlog::info("journal: removed the {} oldest runs (--journal-keep-runs {})", gone,
                       journal_keep_runs);
      sup.set_recorder(
          [&j = *journal](const Event& e, const Json* snapshot) { j.append(e, snapshot); });
      sup.set_run(run);
      // cell.new_run: the events of the fresh batch go to a run of their own.
      sup.set_run_hook([&j = *journal, hash](const Cell& c) {
        return j.begin_run(c.name, c.file.string(), CELLVISOR_VERSION, hash);
      });
      api_options.journal = &*journal;
      spdlog::info("journal: {} run {} in {} (synchronous {})",
                   unfinished ? "resuming" : "recording", run,
                   std::filesystem::absolute(journal_file).string(), journal_sync);
    } catch (const JournalError& e) {
      std::cerr << "cellvisord: " << e.what() << "\n";
      return kStartup;
    }
  }

  std::optional<api::ApiServer> api_server;
  int exit_code = kOk;
  bool started = false;
  packml::State final_state = sup.state();
  auto finish = [&](int code) {
    exit_code = code;
    final_state = sup.state();
    sup.shut_down();
    if (api_server) api_server->stop();
    io.stop();
  };
  std::ofstream event_out;
  if (!event_log.empty()) {
    event_out.open(event_log, std::ios::app);
    if (!event_out) {
      std::cerr << "cellvisord: cannot open event log " << event_log << "\n";
      return kStartup;
    }
  }
  sup.subscribe([&](const Event& e) {
    if (event_out.is_open()) event_out << e.to_json().dump() << "\n" << std::flush;
    if (progress) {
      if (auto line = progress_line(e); !line.empty()) std::cout << line << std::endl;
    }
    if (e.kind != "state") return;
    const std::string s = e.data.value("state", "");
    if (s == "Idle" && autostart && !started) {
      started = true;
      boost::asio::post(io, [&] { sup.command(packml::Command::Start); });
    }
    if (exit_when_complete) {
      if (s == "Complete") boost::asio::post(io, [&] { finish(kOk); });
      if (s == "Held" || s == "Aborted" || (s == "Stopped" && started))
        boost::asio::post(io, [&, s, reason = e.data.value("reason", "")] {
          std::cerr << "cellvisord: cell ended " << s << (reason.empty() ? "" : ": " + reason)
                    << "\n";
          finish(kRunFailed);
        });
    }
  });

  boost::asio::signal_set signals(io, SIGINT, SIGTERM);
  signals.async_wait([&](const boost::system::error_code& ec, int sig) {
    if (ec) return;
    spdlog::info("signal {}: stopping", sig);
    finish(kOk);
  });

  spdlog::info("cell \"{}\" from {}: {} devices, {} places, {} transitions, {} time",
               sup.cell().name, sup.cell().file.string(), sup.cell().devices.size(),
               sup.cell().net.place_count(), sup.cell().net.transition_count(),
               virtual_time ? "virtual" : "real");
  // cell.reload re-reads the same file with the same --param and --set, and checks it as above.
  CellReloader reloader(io, sup, plugins,
                        {cell_path, overrides, patches, limits, allow_unsound, dirs});
  api_options.reload = [&reloader](const ParameterOverrides& p,
                                   std::function<void(ReloadResult)> done) {
    reloader.reload(p, std::move(done));
  };
  if (!no_api) {
    try {
      api_server.emplace(io, sup, plugins, std::move(api_options));
      api_server->start();
    } catch (const std::exception& e) {
      std::cerr << "cellvisord: " << e.what() << "\n";
      return kStartup;
    }
    for (const auto& ep : api_server->endpoints())
      std::cerr << "cellvisord: api listening on " << endpoint_text(ep)
                << (api_server->tls() ? " (tls)" : "") << std::endl;
    for (const auto& ep : api_server->http_endpoints())
      std::cerr << "cellvisord: http listening on " << endpoint_text(ep) << " (dashboard http://"
                << endpoint_text(ep) << "/, WebSocket /api)" << std::endl;
  }
  std::optional<bus::CellBus> cell_bus;
  if (dds_publish) {
    try {
      bus_options.domain = dds_domain;
      cell_bus.emplace(io, sup, bus_options);
      spdlog::info("dds: the cell is published on DDS domain {} (rt/{}/...)", dds_domain,
                   bus::ros_token(sup.cell().name));
    } catch (const std::exception& e) {
      std::cerr << "cellvisord: --dds: " << e.what() << "\n";
      if (api_server) api_server->stop();
      return kStartup;
    }
  }
  // A cell of a line: its handovers go over DDS from the start (before a resume, which sends
  // again what was pending).
  std::optional<bus::LineLink> line;
  if (!sup.cell().handovers.empty()) {
    try {
      line.emplace(io, sup, bus::LineOptions{dds_domain});
      spdlog::info("line: {} handovers on DDS domain {}", sup.cell().handovers.size(), dds_domain);
    } catch (const std::exception& e) {
      std::cerr << "cellvisord: handovers: " << e.what() << "\n";
      if (api_server) api_server->stop();
      return kStartup;
    }
  }
  if (unfinished) {
    try {
      const auto sum = sup.resume(unfinished->snapshot_seq ? &unfinished->snapshot : nullptr,
                                  unfinished->tail, unfinished->last_seq);
      spdlog::info(
          "resuming run {} of {}: {} workpieces done, {} steps were running; the cell is {}",
          unfinished->run.id, sup.cell().name, sum.workpieces_done, sum.steps_running,
          packml::to_string(sum.state));
      for (const auto& u : sum.unresolved)
        spdlog::warn("interrupted step with no known outcome: {}", u);
    } catch (const std::exception& e) {
      std::cerr << "cellvisord: journal " << journal_file << ": run " << unfinished->run.id
                << " cannot be resumed: " << e.what() << " (give --new-run to abandon it)\n";
      if (api_server) api_server->stop();
      return kStartup;
    }
    unfinished.reset();
  } else {
    sup.bring_up();
  }
  if (vclock)
    run_virtual(io, *vclock);
  else
    io.run();

  if (progress) print_summary(std::cout, sup, final_state);
  if (!summary_json.empty()) {
    Json j = sup.statistics().to_json();
    j["state"] = packml::to_string(final_state);
    std::ofstream(summary_json) << j.dump(2) << "\n";
  }
  return exit_code;
}
