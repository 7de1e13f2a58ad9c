// cellctl: the command-line client of cellvisord's control API.
#include <CLI/CLI.hpp>
#include <cellvisor/server/api/client.hpp>
#include <cellvisor/server/api/endpoint.hpp>
#include <cellvisor/server/api/errors.hpp>
#include <cellvisor/server/api/tokens.hpp>
#include <csignal>
#include <cstdlib>
#include <iostream>

#include "watch_format.hpp"

namespace {

using nlohmann::json;
namespace api = cellvisor::server::api;

// Exit codes, for scripts.
enum Exit {
  kOk = 0,
  kRefused =
      1,  // the server refused the request (invalid state, unknown device, failed instruction...)
  kUnauthorised = 2,  // no token, wrong token, or a role too low
  kNoServer = 3,    // cannot connect, timed out, connection lost, or the server broke the protocol
  kWatchEnded = 4,  // watch --until: the cell reached Held, Aborted or Stopped instead
  kUsage = 64,
};

struct Global {
  std::string host = "127.0.0.1:7450";
  std::string token;
  bool json_out = false;
  bool tls = false;
  std::string tls_ca;
  bool insecure = false;
  double timeout_s = 10;
};

int exit_for(const api::RpcError& e) {
  if (e.code() == api::code::kNotAuthenticated || e.code() == api::code::kForbidden ||
      e.code() == api::code::kLoginFailed)
    return kUnauthorised;
  return kRefused;
}

std::unique_ptr<api::ApiClient> connect(const Global& g) {
  api::ClientOptions o;
  api::HostPort hp = api::parse_host_port(g.host);
  o.host = hp.host;
  o.port = hp.port;
  o.tls = g.tls || !g.tls_ca.empty();
  o.tls_ca = g.tls_ca;
  o.tls_verify = !g.insecure;
  o.timeout = std::chrono::milliseconds(static_cast<long long>(g.timeout_s * 1000));
  auto c = std::make_unique<api::ApiClient>(o);
  if (!g.token.empty()) c->call("session.login", {{"token", g.token}});
  return c;
}

void print_state(const json& st) {
  std::cout << st.value("state", "?") << " (" << st.value("mode", "?") << " mode)";
  if (st.contains("reason")) std::cout << ": " << st["reason"].get<std::string>();
  std::cout << "\n  commands: ";
  bool first = true;
  for (const auto& c : st.value("commands", json::array())) {
    std::cout << (first ? "" : ", ") << c.get<std::string>();
    first = false;
  }
  std::cout << (first ? "(none)" : "") << "\n";
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "cellctl: drive a cellvisord over its control API (JSON-RPC 2.0 over TCP).\n"
      "Exit codes: 0 done, 1 refused by the server, 2 not authorised, 3 no server or connection "
      "lost,\n"
      "4 watch --until saw the cell end otherwise, 64 bad usage."};
  app.set_version_flag("--version", std::string("cellctl ") + CELLVISOR_VERSION);
  app.require_subcommand(1);
  Global g;
  if (const char* t = std::getenv("CELLVISOR_TOKEN")) g.token = t;
  if (const char* h = std::getenv("CELLVISOR_HOST")) g.host = h;
  app.add_option("--host", g.host, "cellvisord's API address HOST:PORT (or CELLVISOR_HOST)")
      ->capture_default_str();
  app.add_option("--token", g.token, "Token to log in with (or CELLVISOR_TOKEN)");
  app.add_flag("--json", g.json_out, "Print the raw JSON result instead of a readable form");
  app.add_flag("--tls", g.tls, "Connect with TLS");
  app.add_option("--tls-ca", g.tls_ca,
                 "PEM file of the CA or self-signed certificate to trust (implies --tls)");
  app.add_flag("--insecure", g.insecure, "With TLS, do not verify the server's certificate");
  app.add_option("--timeout", g.timeout_s, "Seconds to wait for each reply")->capture_default_str();

  json params = json::object();
  std::string method;
  std::function<void(const json&)> show;  // the readable form of the result

  auto simple = [&](const std::string& name, const std::string& help, const std::string& m,
                    std::function<void(const json&)> printer) {
    auto* sub = app.add_subcommand(name, help);
    sub->callback([&, m, printer] {
      method = m;
      show = printer;
    });
    return sub;
  };

  auto print_json = [](const json& r) { std::cout << r.dump(2) << "\n"; };
  simple("info", "Server version, this connection's role, limits and methods", "server.info",
         print_json);
  simple("state", "The cell's PackML state, mode and available commands", "cell.state",
         print_state);
  simple("describe", "The whole cell: devices, places, transitions", "cell.describe", print_json);
  simple("marking", "Tokens in every place, enabled and running transitions", "net.marking",
         [](const json& r) {
           for (const auto& [p, n] : r["places"].items())
             if (n.get<long long>() != 0) std::cout << "  " << p << " " << n << "\n";
           std::cout << "enabled: ";
           for (const auto& t : r["enabled"]) std::cout << t.get<std::string>() << " ";
           std::cout << "\nrunning: " << r["running"].size()
                     << (r.value("final", false) ? "\nfinal marking reached" : "") << "\n";
         });
  simple("devices", "Every device, its type, lifecycle state and instructions", "device.list",
         [](const json& r) {
           for (const auto& d : r) {
             std::cout << d["name"].get<std::string>() << "  " << d["type"].get<std::string>()
                       << "  " << d["state"].get<std::string>();
             if (d.contains("fault")) std::cout << "  fault: " << d["fault"].get<std::string>();
             std::cout << "\n  instructions:";
             for (const auto& i : d["instructions"])
               std::cout << " " << i["name"].get<std::string>();
             std::cout << "\n";
           }
         });
  simple("plugins", "Loaded device plugins (admin)", "plugins.list", print_json);

  std::string status_device;
  simple("status", "One device's status", "device.status", print_json)
      ->add_option("device", status_device, "Device name")
      ->required();

  for (const char* c :
       {"start", "stop", "hold", "unhold", "suspend", "unsuspend", "abort", "clear", "reset"}) {
    simple(c, std::string("PackML command ") + c + "; prints the new state", "cell.command",
           print_state)
        ->callback([&, c] {
          method = "cell.command";
          params = {{"command", c}};
          show = print_state;
        });
  }
  std::string mode;
  auto* mode_cmd = app.add_subcommand("mode", "Switch the cell to manual or production mode");
  mode_cmd->add_option("mode", mode, "manual or production")
      ->required()
      ->check(CLI::IsMember({"manual", "production"}));
  mode_cmd->callback([&] {
    method = "cell.command";
    params = {{"mode", mode}};
    show = print_state;
  });

  std::string reason;
  auto* estop_cmd =
      app.add_subcommand("estop", "Emergency stop: every device stops now and the cell aborts");
  estop_cmd->add_option("reason", reason, "Why (goes to the event log)");
  estop_cmd->callback([&] {
    method = "cell.estop";
    if (!reason.empty()) params = {{"reason", reason}};
    show = print_state;
  });

  std::string transition;
  auto* fire_cmd = app.add_subcommand("fire", "Manual mode: fire one enabled transition");
  fire_cmd->add_option("transition", transition, "Transition name")->required();
  fire_cmd->callback([&] {
    method = "net.fire";
    params = {{"transition", transition}};
    show = [](const json&) { std::cout << "fired\n"; };
  });

  std::string ex_device, ex_instruction, ex_args;
  auto* exec_cmd =
      app.add_subcommand("exec", "Manual mode: run one instruction on a device and wait for it");
  exec_cmd->add_option("device", ex_device, "Device name")->required();
  exec_cmd->add_option("instruction", ex_instruction, "Instruction name")->required();
  exec_cmd->add_option("args", ex_args, "Arguments as a JSON object, e.g. '{\"to\":\"B\"}'");
  exec_cmd->callback([&] {
    method = "device.execute";
    params = {{"device", ex_device}, {"instruction", ex_instruction}};
    if (!ex_args.empty()) {
      json a = json::parse(ex_args, nullptr, false);
      if (a.is_discarded() || !a.is_object())
        throw CLI::ValidationError("args", "expected a JSON object: " + ex_args);
      params["args"] = a;
    }
    show = [](const json& r) { std::cout << r["result"].dump() << "\n"; };
  });

  // --param NAME=INTEGER of reload and new-run.
  auto parse_params = [](const std::vector<std::string>& list) {
    json values = json::object();
    for (const auto& kv : list) {
      const auto eq = kv.find('=');
      std::size_t used = 0;
      long long v = 0;
      try {
        if (eq == std::string::npos || eq == 0) throw std::invalid_argument(kv);
        v = std::stoll(kv.substr(eq + 1), &used);
      } catch (const std::exception&) {
        used = 0;
      }
      if (used == 0 || used != kv.size() - eq - 1)
        throw CLI::ValidationError("--param", "expected NAME=INTEGER: " + kv);
      values[kv.substr(0, eq)] = v;
    }
    return values;
  };
  std::vector<std::string> reload_params;
  auto* reload_cmd = app.add_subcommand("reload",
                                        "Re-read the cell file cellvisord started with and replace "
                                        "the cell, not while it runs (admin)");
  reload_cmd
      ->add_option("--param", reload_params,
                   "Set a cell parameter for this reload, NAME=INTEGER (repeatable)")
      ->allow_extra_args(false);
  reload_cmd->callback([&] {
    method = "cell.reload";
    json values = parse_params(reload_params);
    if (!values.empty()) params = {{"params", values}};
    show = [](const json& r) {
      std::cout << "reloaded cell " << r.value("cell", "?") << " (generation "
                << r.value("generation", 0) << "), now " << r.value("state", "?") << "\n";
      for (const auto& w : r.value("warnings", json::array()))
        std::cout << "warning: " << w.get<std::string>() << "\n";
    };
  });

  std::vector<std::string> run_params;
  auto* new_run_cmd = app.add_subcommand("new-run",
                                         "Begin a fresh batch from the initial marking, in Idle, "
                                         "Stopped, Complete or Aborted (operator)");
  new_run_cmd
      ->add_option("--param", run_params,
                   "Set a cell parameter for this run, NAME=INTEGER (repeatable)")
      ->allow_extra_args(false);
  new_run_cmd->callback([&] {
    method = "cell.new_run";
    json values = parse_params(run_params);
    if (!values.empty()) params = {{"params", values}};
    show = [](const json& r) {
      std::cout << "run " << r.value("run", 0) << " of " << r.value("cell", "?") << " begins, now "
                << r.value("state", "?");
      const json ps = r.value("parameters", json::object());
      for (const auto& [k, v] : ps.items()) std::cout << " " << k << "=" << v.dump();
      std::cout << "\n";
    };
  });

  std::uint64_t resolve_step = 0;
  std::string resolve_outcome;
  auto* resolve_cmd = app.add_subcommand(
      "resolve", "Decide an interrupted step's outcome after a resume: done, retry or failed (operator)");
  resolve_cmd->add_option("step", resolve_step, "The step's id (cell.state lists steps_interrupted)")->required();
  resolve_cmd->add_option("outcome", resolve_outcome, "done, retry or failed")
      ->required()
      ->check(CLI::IsMember({"done", "retry", "failed"}));
  resolve_cmd->callback([&] {
    method = "journal.resolve";
    params = {{"step", resolve_step}, {"outcome", resolve_outcome}};
    show = [&](const json& r) {
      std::cout << "step " << resolve_step << " resolved as " << resolve_outcome << "; "
                << r.value("steps_interrupted", json::array()).size() << " interrupted steps left, cell "
                << r.value("state", "?") << "\n";
    };
  });

  std::string call_method, call_params;
  auto* call_cmd =
      app.add_subcommand("call", "Any method with raw JSON params; prints the whole reply");
  call_cmd->add_option("method", call_method, "Method name, e.g. cell.state")->required();
  call_cmd->add_option("params", call_params, "Params as a JSON object");

  std::vector<std::string> kinds, devices;
  std::string until;
  long long count = 0;
  auto* watch_cmd = app.add_subcommand("watch", "Print live events, one line each, until Ctrl-C");
  watch_cmd
      ->add_option("--kinds", kinds,
                   "Only these kinds (state, mode, step, step.start, device, estop, ...)")
      ->delimiter(',');
  watch_cmd->add_option("--devices", devices, "Only events of these devices")->delimiter(',');
  watch_cmd->add_option("--until", until,
                        "Exit 0 when the cell reaches this state (exit 4 if it ends Held, Aborted "
                        "or Stopped first)");
  watch_cmd->add_option("--count", count, "Exit after this many events");

  std::int64_t j_run = 0;
  std::uint64_t j_since = 0, j_until = 0, j_limit = 0;
  std::vector<std::string> j_kinds, j_devices, j_transitions;
  bool j_newest = false;
  auto* journal_cmd = app.add_subcommand(
      "journal", "Events recorded in cellvisord's journal, one line each (seq first)");
  auto* j_run_opt =
      journal_cmd->add_option("--run", j_run, "Run number (default: the current run)");
  auto* j_since_opt = journal_cmd->add_option("--since", j_since, "Only events after this seq");
  auto* j_until_opt = journal_cmd->add_option("--until", j_until, "Only events up to this seq");
  journal_cmd->add_option("--kind", j_kinds, "Only these kinds (step matches step.start, ...)")
      ->delimiter(',');
  journal_cmd->add_option("--device", j_devices, "Only events of these devices")->delimiter(',');
  journal_cmd->add_option("--transition", j_transitions, "Only events of these transitions")
      ->delimiter(',');
  auto* j_limit_opt =
      journal_cmd->add_option("--limit", j_limit, "At most N events (default 1000, at most 10000)");
  journal_cmd->add_flag("--newest", j_newest, "Newest events first");
  journal_cmd->callback([&] {
    method = "journal.query";
    params = json::object();
    if (*j_run_opt) params["run"] = j_run;
    if (*j_since_opt) params["since"] = j_since;
    if (*j_until_opt) params["until"] = j_until;
    if (!j_kinds.empty()) params["kinds"] = j_kinds;
    if (!j_devices.empty()) params["devices"] = j_devices;
    if (!j_transitions.empty()) params["transitions"] = j_transitions;
    if (*j_limit_opt) params["limit"] = j_limit;
    if (j_newest) params["order"] = "desc";
    show = [&](const json& r) {
      for (const auto& e : r["events"]) {
        std::string seq = std::to_string(e.value("seq", std::uint64_t{0}));
        if (seq.size() < 6) seq.insert(0, 6 - seq.size(), ' ');
        std::cout << seq << "  " << cellvisor::cellctl::event_line(e) << "\n";
      }
      if (r.value("more", false) && !r["events"].empty()) {
        const auto last = r["events"].back().value("seq", std::uint64_t{0});
        std::cerr << "cellctl: more events match; the next page: "
                  << (j_newest ? "--until " + std::to_string(last - 1)
                               : "--since " + std::to_string(last))
                  << "\n";
      }
    };
  });

  std::string to_hash;
  auto* hash_cmd = app.add_subcommand(
      "hash-token", "Print a tokens-file line for a token (read from stdin if not given)");
  std::string hash_role = "operator";
  hash_cmd->add_option("token", to_hash, "The token");
  hash_cmd->add_option("--role", hash_role, "Role of the line")
      ->check(CLI::IsMember({"observer", "operator", "admin"}))
      ->capture_default_str();

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? kOk : kUsage;
  }

  if (hash_cmd->parsed()) {
    if (to_hash.empty() && !std::getline(std::cin, to_hash)) {
      std::cerr << "cellctl hash-token: no token given\n";
      return kUsage;
    }
    std::cout << hash_role << " " << api::sha256_hex(to_hash) << "\n";
    return kOk;
  }

  try {
    auto client = connect(g);
    if (call_cmd->parsed()) {
      json p = json::object();
      if (!call_params.empty()) {
        p = json::parse(call_params, nullptr, false);
        if (p.is_discarded()) {
          std::cerr << "cellctl call: params are not JSON: " << call_params << "\n";
          return kUsage;
        }
      }
      json reply = client->request(call_method, p);
      std::cout << reply.dump(g.json_out ? -1 : 2) << "\n";
      if (reply.contains("error"))
        return exit_for(api::RpcError(reply["error"].value("code", 0), "", {}));
      return kOk;
    }
    if (watch_cmd->parsed()) {
      json f = json::object();
      if (!kinds.empty()) f["kinds"] = kinds;
      if (!devices.empty()) f["devices"] = devices;
      json sub = client->call("events.subscribe", f);
      std::uint64_t last = sub.value("seq", std::uint64_t{0});
      std::cerr << "cellctl: watching events after seq " << last << std::endl;
      if (!until.empty()) {
        // The state may already be the one awaited.
        json st = client->call("cell.state");
        if (st.value("state", "") == until) return kOk;
      }
      long long seen = 0;
      for (;;) {
        auto n = client->next_notification(std::chrono::milliseconds(0));
        if (!n) continue;
        const std::string m = n->value("method", "");
        if (m == "lagged") {
          std::cout << "(lagged: events from seq " << (*n)["params"].value("first_missed", 0)
                    << " were dropped)" << std::endl;
          continue;
        }
        if (m != "event") continue;
        const json& e = (*n)["params"];
        const std::uint64_t seq = e.value("seq", std::uint64_t{0});
        if (g.json_out)
          std::cout << e.dump() << std::endl;
        else if (auto line = cellvisor::cellctl::event_line(e); !line.empty())
          std::cout << line << std::endl;
        last = seq;
        ++seen;
        if (!until.empty() && e.value("kind", "") == "state") {
          const std::string s = e.value("state", "");
          if (s == until) return kOk;
          if (s == "Held" || s == "Aborted" || s == "Stopped") {
            std::cerr << "cellctl watch: the cell reached " << s << ", not " << until << "\n";
            return kWatchEnded;
          }
        }
        if (count > 0 && seen >= count) return kOk;
      }
    }
    json result = client->call(method, params);
    if (g.json_out || !show)
      std::cout << result.dump() << "\n";
    else
      show(result);
    return kOk;
  } catch (const api::RpcError& e) {
    std::cerr << "cellctl: " << e.what() << "\n";
    if (e.data().is_object() &&
        e.data().contains("diagnostics"))  // cell.reload: every problem, located
      for (const auto& d : e.data()["diagnostics"])
        std::cerr << "error: " << d.value("file", "") << ": " << d.value("pointer", "") << ": "
                  << d.value("message", "") << "\n";
    if (g.json_out && !e.data().is_null()) std::cerr << e.data().dump() << "\n";
    return exit_for(e);
  } catch (const api::ClientError& e) {
    std::cerr << "cellctl: " << e.what() << "\n";
    return kNoServer;
  } catch (const std::invalid_argument& e) {
    std::cerr << "cellctl: --host " << e.what() << "\n";
    return kUsage;
  } catch (const std::exception& e) {
    std::cerr << "cellctl: " << e.what() << "\n";
    return kNoServer;
  }
}
