#include "dispatcher.hpp"

#include <spdlog/spdlog.h>

#include <cellvisor/files.hpp>
#include <cellvisor/server/api/errors.hpp>
#include <cellvisor/server/diagnostic.hpp>
#include <cellvisor/server/journal.hpp>
#include <limits>

namespace cellvisor::server::api {

namespace {

std::string dump(const Json& j) {
  return j.dump(-1, ' ', false, Json::error_handler_t::replace);
}

Json strict_object(Json properties = Json::object(), Json required = Json::array()) {
  Json s = {
      {"type", "object"}, {"additionalProperties", false}, {"properties", std::move(properties)}};
  if (!required.empty()) s["required"] = std::move(required);
  return s;
}

const Json kStringArray = {{"type", "array"}, {"items", {{"type", "string"}}}};

}  // namespace

bool EventFilter::matches(const Event& e) const {
  if (!kinds.empty()) {
    bool hit = kinds.contains(e.kind);
    for (auto it = kinds.begin(); !hit && it != kinds.end(); ++it)
      hit = e.kind.size() > it->size() && e.kind.starts_with(*it) && e.kind[it->size()] == '.';
    if (!hit) return false;
  }
  auto named = [&](const char* key, const auto& set) {
    if (set.empty()) return true;
    auto it = e.data.find(key);
    return it != e.data.end() && it->is_string() &&
           set.contains(it->template get_ref<const std::string&>());
  };
  return named("device", devices) && named("transition", transitions);
}

Json EventFilter::to_json() const {
  return {{"kinds", kinds}, {"devices", devices}, {"transitions", transitions}};
}

std::string reply_text(const Json& id, const Result& r) {
  return reply_with_id_text(dump(id), r);
}

std::string reply_with_id_text(std::string_view id_text, const Result& r) {
  std::string s;
  s.reserve(256);  // most replies fit: one allocation
  s += "{\"jsonrpc\":\"2.0\",\"id\":";
  s += id_text;
  if (r.ok) {
    s += ",\"result\":";
    if (r.text.empty())
      s += dump(r.value);
    else
      s += r.text;
  } else {
    Json e = {{"code", r.code}, {"message", r.message}};
    if (!r.data.is_null()) e["data"] = r.data;
    s += ",\"error\":";
    s += dump(e);
  }
  s += '}';
  return s;
}

namespace {

// Walks JSON text that has already parsed, so it only needs to find where things end.
struct IdScanner {
  std::string_view t;
  std::size_t i = 0;

  bool done() const { return i >= t.size(); }
  void space() {
    while (i < t.size() && (t[i] == ' ' || t[i] == '\t' || t[i] == '\n' || t[i] == '\r')) ++i;
  }
  void skip_string() {  // at '"': to just past the closing quote
    for (++i; i < t.size();) {
      const char c = t[i++];
      if (c == '\\')
        ++i;
      else if (c == '"')
        return;
    }
  }
  void skip_value() {
    if (done()) return;
    if (t[i] == '"') return skip_string();
    if (t[i] == '{' || t[i] == '[') {
      std::size_t depth = 0;
      while (i < t.size()) {
        const char c = t[i];
        if (c == '"') {
          skip_string();
          continue;
        }
        if (c == '{' || c == '[')
          ++depth;
        else if ((c == '}' || c == ']') && --depth == 0) {
          ++i;
          return;
        }
        ++i;
      }
      return;
    }
    while (i < t.size() && t[i] != ',' && t[i] != ']' && t[i] != '}' && t[i] != ' ' &&
           t[i] != '\t' && t[i] != '\n' && t[i] != '\r')
      ++i;
  }
  static bool is_id_key(std::string_view key) {  // key with its quotes
    if (key == "\"id\"") return true;
    if (key.find('\\') == std::string_view::npos) return false;
    try {
      const Json k = Json::parse(key);
      return k.is_string() && k.get_ref<const std::string&>() == "id";
    } catch (const Json::exception&) {
      return false;
    }
  }
  // At '{': to just past the matching '}'; the text of the last "id" member if it is a number.
  std::string object_id() {
    std::string id;
    ++i;
    for (;;) {
      space();
      if (done() || t[i] != '"') break;
      const std::size_t k = i;
      skip_string();
      const bool is_id = is_id_key(t.substr(k, i - k));
      space();
      if (done() || t[i] != ':') break;
      ++i;
      space();
      const std::size_t v = i;
      skip_value();
      if (is_id)
        id = v < t.size() && (t[v] == '-' || (t[v] >= '0' && t[v] <= '9'))
                 ? std::string(t.substr(v, i - v))
                 : "";
      space();
      if (done() || t[i] != ',') break;
      ++i;
    }
    if (!done() && t[i] == '}') ++i;
    return id;
  }
};

}  // namespace

std::vector<std::string> raw_numeric_ids(std::string_view text) {
  IdScanner s{text};
  if (text.starts_with("\xEF\xBB\xBF")) s.i = 3;  // the parser skips a byte-order mark
  s.space();
  if (s.done()) return {};
  if (text[s.i] == '{') return {s.object_id()};
  std::vector<std::string> ids;
  if (text[s.i] != '[') return ids;
  ++s.i;
  for (;;) {
    s.space();
    if (s.done() || text[s.i] == ']') break;
    if (text[s.i] == '{') {
      ids.push_back(s.object_id());
    } else {
      s.skip_value();
      ids.emplace_back();
    }
    s.space();
    if (s.done() || text[s.i] != ',') break;
    ++s.i;
  }
  return ids;
}

// ---------------------------------------------------------------------------------------------
Dispatcher::Dispatcher(Supervisor& supervisor, const PluginRegistry& plugins,
                       const ApiOptions& options, bool tls)
    : sup_(supervisor), plugins_(plugins), options_(options), tls_(tls) {

  add("server.info", Role::None, strict_object(), [this](Session& s, const Json&, Reply reply) {
    reply(Result::success({{"server", "cellvisord"},
                           {"version", CELLVISOR_VERSION},
                           {"protocol", "jsonrpc-2.0"},
                           {"cell", sup_.cell().name},
                           {"role", to_string(s.role)},
                           {"authenticated", s.authenticated},
                           {"tls", tls_},
                           {"anonymous_observer", options_.allow_anonymous_observer},
                           {"limits",
                            {{"max_line_bytes", options_.max_line_bytes},
                             {"max_connections", options_.max_connections},
                             {"max_connections_per_address", options_.max_connections_per_address},
                             {"reserved_connections", options_.reserved_connections},
                             {"idle_timeout_s", options_.idle_timeout.count()},
                             {"line_timeout_s", options_.line_timeout.count() / 1000.0},
                             {"login_timeout_s", options_.login_timeout.count() / 1000.0},
                             {"event_queue_limit", options_.event_queue_limit}}},
                           {"methods", method_names()}}));
  });

  add("session.login", Role::None, strict_object({{"token", {{"type", "string"}}}}, {"token"}),
      [this](Session& s, const Json& p, Reply reply) {
        auto grant = options_.tokens.find(p["token"].get_ref<const std::string&>());
        if (!grant) {
          spdlog::warn("api: {}: session.login with an unknown token", s.peer);
          reply(Result::failure(code::kLoginFailed, "session.login: unknown token"));
          return;
        }
        s.role = grant->role;
        s.authenticated = true;
        s.label = grant->label;
        spdlog::info("api: {}: logged in as {} ({})", s.peer, to_string(s.role), s.label);
        reply(Result::success({{"role", to_string(s.role)}, {"label", s.label}}));
      });

  add("cell.describe", Role::Observer, strict_object(), [this](Session&, const Json&, Reply reply) {
    Json d = sup_.describe_json();
    if (options_.describe_extension) options_.describe_extension(d);
    reply(Result::success(std::move(d)));
  });

  add("cell.state", Role::Observer, strict_object(),
      [this](Session&, const Json&, Reply reply) { reply(Result::success_text(sup_.state_text())); });

  add("cell.command", Role::Operator,
      strict_object({{"command", {{"type", "string"}}}, {"mode", {{"type", "string"}}}}),
      [this](Session& s, const Json& p, Reply reply) {
        const bool has_c = p.contains("command"), has_m = p.contains("mode");
        if (has_c == has_m) {
          reply(Result::failure(code::kInvalidParams,
                                "cell.command: give either \"command\" or \"mode\"",
                                {{"pointer", "/params"}}));
          return;
        }
        CommandResult r;
        if (has_c) {
          const auto& text = p["command"].get_ref<const std::string&>();
          auto c = packml::parse_command(text);
          if (!c) {
            reply(Result::failure(
                code::kInvalidParams,
                "invalid params at /params/command: unknown command \"" + text +
                    "\" (start, stop, hold, unhold, suspend, unsuspend, abort, clear, reset)",
                {{"pointer", "/params/command"}}));
            return;
          }
          spdlog::info("api: {}: command {}", s.peer, packml::to_string(*c));
          r = sup_.command(*c);
        } else {
          const auto& text = p["mode"].get_ref<const std::string&>();
          auto m = packml::parse_mode(text);
          if (!m) {
            reply(Result::failure(code::kInvalidParams,
                                  "invalid params at /params/mode: unknown mode \"" + text +
                                      "\" (production, manual)",
                                  {{"pointer", "/params/mode"}}));
            return;
          }
          spdlog::info("api: {}: mode {}", s.peer, packml::to_string(*m));
          r = sup_.set_mode(*m);
        }
        Json st = sup_.state_json();
        if (!r.ok) {
          reply(Result::failure(
              code::kInvalidState, r.error,
              {{"state", st["state"]}, {"mode", st["mode"]}, {"commands", st["commands"]}}));
          return;
        }
        reply(Result::success(std::move(st)));
      });

  add(
      "cell.estop", Role::Observer,
      strict_object({{"reason", {{"type", "string"}, {"maxLength", 500}}}}),
      [this](Session& s, const Json& p, Reply reply) {
        std::string reason = p.value("reason", "");
        if (reason.empty()) reason = "cell.estop from " + (s.label.empty() ? s.peer : s.label);
        sup_.estop(reason);
        reply(Result::success(sup_.state_json()));
      },
      true);

  add("cell.reload", Role::Admin,
      strict_object(
          {{"params", {{"type", "object"}, {"additionalProperties", {{"type", "integer"}}}}}}),
      [this](Session& s, const Json& p, Reply reply) {
        if (!options_.reload) {
          reply(Result::failure(code::kNotAvailable,
                                "cell.reload: this server cannot reload its cell"));
          return;
        }
        ParameterOverrides params;  // check_integers has made sure each is a 64-bit integer
        if (auto it = p.find("params"); it != p.end())
          for (const auto& [name, value] : it->items()) params[name] = value.get<long long>();
        spdlog::info("api: {}: cell.reload", s.peer);
        options_.reload(params, [this, reply](ReloadResult r) { reply(reload_result(r)); });
      });

  add("cell.new_run", Role::Operator,
      strict_object(
          {{"params", {{"type", "object"}, {"additionalProperties", {{"type", "integer"}}}}}}),
      [this](Session& s, const Json& p, Reply reply) {
        ParameterOverrides params;
        bool changed = false;  // a parameter other than the cell's: the cell is read again with it
        if (auto it = p.find("params"); it != p.end())
          for (const auto& [name, value] : it->items()) {
            params[name] = value.get<long long>();
            auto now = sup_.cell().parameters.find(name);
            changed |= now == sup_.cell().parameters.end() || now->second != params[name];
          }
        const std::string by = to_string(s.role) + (s.label.empty() ? " " + s.peer : " " + s.label);
        auto begin = [this, by, reply] {
          auto r = sup_.new_run(by);
          if (!r.ok) {
            Json st = sup_.state_json();
            reply(Result::failure(
                code::kInvalidState, "cell.new_run: " + r.error,
                {{"state", st["state"]}, {"mode", st["mode"]}, {"commands", st["commands"]}}));
            return;
          }
          const Cell& c = sup_.cell();
          reply(Result::success({{"run", sup_.run()},
                                 {"cell", c.name},
                                 {"parameters", c.parameters},
                                 {"generation", sup_.generation()},
                                 {"state", packml::to_string(sup_.state())}}));
        };
        spdlog::info("api: {}: cell.new_run{}", s.peer, changed ? " with new parameters" : "");
        if (auto why = sup_.new_run_refusal()) {
          Json st = sup_.state_json();
          reply(Result::failure(
              code::kInvalidState, "cell.new_run: " + *why,
              {{"state", st["state"]}, {"mode", st["mode"]}, {"commands", st["commands"]}}));
          return;
        }
        if (!changed) return begin();
        if (!options_.reload) {
          reply(Result::failure(
              code::kNotAvailable,
              "cell.new_run: this server cannot read its cell again with other parameters"));
          return;
        }
        // Other parameters may change the devices' settings and the final marking, not only the
        // initial one: the cell is read and checked again as cell.reload does, then the run begins.
        options_.reload(params, [this, reply, begin](ReloadResult r) {
          if (!r.ok) return reply(reload_result(r, "cell.new_run"));
          begin();
        });
      });

  add("net.marking", Role::Observer, strict_object(),
      [this](Session&, const Json&, Reply reply) { reply(Result::success(sup_.marking_json())); });

  add("net.fire", Role::Operator,
      strict_object({{"transition", {{"type", "string"}}}}, {"transition"}),
      [this](Session&, const Json& p, Reply reply) {
        const auto& name = p["transition"].get_ref<const std::string&>();
        if (sup_.mode() != packml::Mode::Manual) {
          reply(Result::failure(code::kManualModeRequired,
                                "net.fire needs Manual mode (cell.command {\"mode\":\"manual\"})"));
          return;
        }
        auto t = sup_.cell().net.find_transition(name);
        if (!t) {
          reply(Result::failure(code::kUnknownTransition,
                                "net.fire: no transition \"" + name + "\"",
                                {{"pointer", "/params/transition"}}));
          return;
        }
        if (!sup_.net().is_enabled(*t)) {
          reply(Result::failure(code::kNotEnabled,
                                "net.fire: transition \"" + name + "\" is not enabled"));
          return;
        }
        auto r = sup_.fire(name);
        if (!r.ok) {
          reply(Result::failure(code::kInvalidState, r.error));
          return;
        }
        reply(Result::success(sup_.marking_json()));
      });

  add("device.list", Role::Observer, strict_object(),
      [this](Session&, const Json&, Reply reply) { reply(Result::success(sup_.devices_json())); });

  add("device.status", Role::Observer,
      strict_object({{"device", {{"type", "string"}}}}, {"device"}),
      [this](Session&, const Json& p, Reply reply) {
        try {
          // Answered when the device's own thread gets to it: a device whose status() blocks holds
          // only this request, until the watchdog abandons the device and answers it.
          sup_.device_status(p["device"].get<std::string>(),
                             [reply](Json status) { reply(Result::success(std::move(status))); });
        } catch (const std::out_of_range&) {
          reply(
              Result::failure(code::kUnknownDevice,
                              "device.status: no device \"" + p["device"].get<std::string>() + "\"",
                              {{"pointer", "/params/device"}}));
        }
      });

  add("device.model", Role::Observer,
      strict_object({{"device", {{"type", "string"}, {"maxLength", 200}}}}, {"device"}),
      [this](Session&, const Json& p, Reply reply) {
        const auto& name = p["device"].get_ref<const std::string&>();
        try {
          reply(Result::success(sup_.device_model_json(name)));
        } catch (const std::out_of_range&) {
          reply(Result::failure(code::kUnknownDevice, "device.model: no device \"" + name + "\"",
                                {{"pointer", "/params/device"}}));
        }
      });

  add("device.execute", Role::Operator,
      strict_object({{"device", {{"type", "string"}}},
                     {"instruction", {{"type", "string"}}},
                     {"args", {{"type", "object"}}}},
                    {"device", "instruction"}),
      [this](Session& s, const Json& p, Reply reply) {
        const std::string device = p["device"], instruction = p["instruction"];
        const Json args = p.value("args", Json::object());
        if (sup_.mode() != packml::Mode::Manual) {
          reply(Result::failure(
              code::kManualModeRequired,
              "device.execute needs Manual mode (cell.command {\"mode\":\"manual\"})"));
          return;
        }
        if (sup_.state() == packml::State::Execute) {
          reply(Result::failure(code::kInvalidState,
                                "device.execute is not allowed while the cell is in Execute",
                                {{"state", "Execute"}}));
          return;
        }
        const Json devices = sup_.devices_json();
        const Json* dev = nullptr;
        for (const auto& d : devices)
          if (d["name"] == device) dev = &d;
        if (!dev) {
          reply(Result::failure(code::kUnknownDevice,
                                "device.execute: no device \"" + device + "\"",
                                {{"pointer", "/params/device"}}));
          return;
        }
        if ((*dev)["state"] != "active") {
          reply(Result::failure(code::kDeviceUnavailable, "device.execute: device \"" + device +
                                                              "\" is " +
                                                              (*dev)["state"].get<std::string>()));
          return;
        }
        const Json* spec = nullptr;
        for (const auto& i : (*dev)["instructions"])
          if (i["name"] == instruction) spec = &i;
        if (!spec) {
          reply(Result::failure(code::kUnknownInstruction,
                                "device.execute: device \"" + device + "\" has no instruction \"" +
                                    instruction + "\"",
                                {{"pointer", "/params/instruction"}}));
          return;
        }
        if (spec->contains("args_schema") && !(*spec)["args_schema"].is_null()) {
          auto violations = JsonSchema((*spec)["args_schema"]).validate(args);
          if (!violations.empty()) {
            const std::string ptr = "/params/args" + violations[0].pointer;
            reply(Result::failure(code::kInvalidParams,
                                  "invalid params at " + ptr + ": " + violations[0].message,
                                  {{"pointer", ptr}}));
            return;
          }
        }
        spdlog::info("api: {}: execute {}.{}", s.peer, device, instruction);
        auto r =
            sup_.execute_manual(device, instruction, args, [reply, device, instruction](Outcome o) {
              if (o.ok) {
                reply(Result::success(
                    {{"device", device}, {"instruction", instruction}, {"result", o.result}}));
              } else {
                reply(Result::failure(code::kInstructionFailed,
                                      device + "." + instruction + " failed: " + o.code +
                                          (o.message.empty() ? "" : " (" + o.message + ")"),
                                      {{"code", o.code}, {"message", o.message}}));
              }
            });
        if (!r.ok) reply(Result::failure(code::kInvalidState, r.error));
      });

  Json filter_schema = strict_object(
      {{"kinds", kStringArray}, {"devices", kStringArray}, {"transitions", kStringArray}});
  add("events.subscribe", Role::Observer, filter_schema,
      [this](Session& s, const Json& p, Reply reply) {
        EventFilter f;
        for (const char* key : {"kinds", "devices", "transitions"}) {
          if (!p.contains(key)) continue;
          auto& set = key[0] == 'k' ? f.kinds : key[0] == 'd' ? f.devices : f.transitions;
          for (const auto& v : p[key]) set.insert(v.get<std::string>());
        }
        s.subscription = f;
        reply(Result::success(
            {{"subscribed", true}, {"seq", sup_.last_seq()}, {"filter", f.to_json()}}));
      });

  add("events.unsubscribe", Role::Observer, strict_object(),
      [](Session& s, const Json&, Reply reply) {
        const bool was = s.subscription.has_value();
        s.subscription.reset();
        reply(Result::success({{"subscribed", false}, {"was_subscribed", was}}));
      });

  // Cell-clock seconds become 64-bit nanoseconds: a billion seconds (31 years) is far inside.
  const Json seq = {{"type", "integer"}, {"minimum", 0}},
             seconds = {{"type", "number"}, {"minimum", 0}, {"maximum", 1e9}};
  add("journal.query", Role::Observer,
      strict_object(
          {{"run", {{"type", "integer"}, {"minimum", 1}}},
           {"since", seq},
           {"until", seq},
           {"kinds", kStringArray},
           {"devices", kStringArray},
           {"transitions", kStringArray},
           {"from_time", seconds},
           {"to_time", seconds},
           {"limit", {{"type", "integer"}, {"minimum", 1}, {"maximum", JournalQuery::kMaxLimit}}},
           {"order", {{"enum", {"asc", "desc"}}}}}),
      [this](Session&, const Json& p, Reply reply) {
        if (!options_.journal) {
          reply(Result::failure(
              code::kNotAvailable,
              "journal.query: this cellvisord keeps no journal (start it with --journal FILE)"));
          return;
        }
        JournalQuery q;
        if (p.contains("run")) q.run = p["run"].get<std::int64_t>();
        q.since = p.value("since", std::uint64_t{0});
        if (p.contains("until")) q.until = p["until"].get<std::uint64_t>();
        for (const auto& k : p.value("kinds", Json::array())) q.kinds.insert(k.get<std::string>());
        for (const auto& d : p.value("devices", Json::array()))
          q.devices.insert(d.get<std::string>());
        for (const auto& t : p.value("transitions", Json::array()))
          q.transitions.insert(t.get<std::string>());
        // Rounded, not truncated: a time read from an event finds that event.
        auto at = [](const Json& s) {
          return TimePoint(
              std::chrono::round<Duration>(std::chrono::duration<double>(s.get<double>())));
        };
        if (p.contains("from_time")) q.from_time = at(p["from_time"]);
        if (p.contains("to_time")) q.to_time = at(p["to_time"]);
        q.limit = p.value("limit", JournalQuery::kDefaultLimit);
        q.descending = p.value("order", "asc") == "desc";
        try {
          JournalPage page = options_.journal->query(q);
          Json run = page.run.to_json();
          run["current"] = page.run.id == options_.journal->current_run();
          Json events = Json::array();
          for (const auto& e : page.events) events.push_back(e.to_json());
          reply(Result::success(
              {{"run", std::move(run)}, {"events", std::move(events)}, {"more", page.more}}));
        } catch (const JournalUnknownRun& e) {
          reply(Result::failure(code::kInvalidParams,
                                std::string("invalid params at /params/run: ") + e.what(),
                                {{"pointer", "/params/run"}}));
        } catch (const JournalError& e) {
          reply(Result::failure(code::kNotAvailable, std::string("journal.query: ") + e.what()));
        }
      });

  add("journal.resolve", Role::Operator,
      strict_object({{"step", {{"type", "integer"}, {"minimum", 1}}},
                     {"outcome", {{"enum", {"done", "retry", "failed"}}}}},
                    {"step", "outcome"}),
      [this](Session& s, const Json& p, Reply reply) {
        const std::string o = p["outcome"];
        const auto outcome = o == "done"    ? Supervisor::Resolution::done
                             : o == "retry" ? Supervisor::Resolution::retry
                                            : Supervisor::Resolution::failed;
        const std::string by = to_string(s.role) + (s.label.empty() ? " " + s.peer : " " + s.label);
        const auto step = p["step"].get<InstructionId>();
        spdlog::info("api: {}: journal.resolve step {} as {}", s.peer, step, o);
        auto r = sup_.resolve(step, outcome, by);
        if (!r.ok) {
          reply(Result::failure(code::kInvalidParams, "journal.resolve: " + r.error, {{"pointer", "/params/step"}}));
          return;
        }
        reply(Result::success(sup_.state_json()));
      });

  // What each device type accepts is public knowledge (no token): a cell editor needs it.
  add("plugins.describe", Role::None, strict_object({{"type", {{"type", "string"}}}}),
      [this](Session&, const Json& p, Reply reply) {
        const std::string type = p.value("type", "");
        if (!type.empty() && !plugins_.has_type(type)) {
          auto known = plugins_.types();
          reply(Result::failure(code::kInvalidParams,
                                "plugins.describe: no plugin provides device type \"" + type +
                                    "\"" + did_you_mean(type, known),
                                {{"pointer", "/params/type"}}));
          return;
        }
        reply(Result::success(plugins_.describe_types(type)));
      });

  add("plugins.list", Role::Admin, strict_object(), [this](Session&, const Json&, Reply reply) {
    Json out = Json::array();
    for (const auto& p : plugins_.plugins())
      out.push_back({{"file", p.file.string()},
                     {"name", p.name},
                     {"version", p.version},
                     {"sdk_version", p.sdk_version},
                     {"types", p.types}});
    reply(Result::success(std::move(out)));
  });
}

Result Dispatcher::reload_result(const ReloadResult& r, const std::string& method) const {
  if (r.ok) {
    const Cell& c = sup_.cell();
    return Result::success({{"cell", c.name},
                            {"generation", r.generation},
                            {"file", c.file.string()},
                            {"parameters", c.parameters},
                            {"state", packml::to_string(r.state)},
                            {"warnings", r.warnings}});
  }
  if (r.busy)
    return Result::failure(
        code::kReloadInProgress,
        method + ": another reload is still being checked; the cell in use is unchanged");
  if (!r.diagnostics.empty()) {
    Json list = Json::array();
    for (const auto& d : r.diagnostics)
      list.push_back({{"file", d.file}, {"pointer", d.pointer}, {"message", d.message}});
    const std::size_t n = r.diagnostics.size();
    return Result::failure(
        code::kInvalidCell,
        method + ": " + std::to_string(n) + (n == 1 ? " error" : " errors") + ", first " +
            r.diagnostics.front().to_string() + "; the cell in use is unchanged",
        {{"diagnostics", std::move(list)}, {"generation", r.generation}, {"warnings", r.warnings}});
  }
  Json st = sup_.state_json();
  return Result::failure(
      code::kInvalidState, method + ": " + r.error,
      {{"state", st["state"]}, {"mode", st["mode"]}, {"commands", st["commands"]}});
}

void Dispatcher::add(const std::string& name, Role role, Json schema, Handler h, bool any_token) {
  Method m;
  m.role = role;
  m.any_token = any_token;
  m.requires_params = schema.contains("required");
  m.validator = std::make_unique<JsonSchema>(schema);
  m.schema = std::move(schema);
  m.handler = std::move(h);
  methods_.emplace(name, std::move(m));
}

std::vector<std::string> Dispatcher::method_names() const {
  std::vector<std::string> names;
  for (const auto& [n, m] : methods_) names.push_back(n);
  std::sort(names.begin(), names.end());
  return names;
}

std::optional<Result> Dispatcher::check_access(const std::string& name, const Method& m,
                                               const Session& s) const {
  if (m.role == Role::None) return std::nullopt;
  if (m.any_token && s.authenticated) return std::nullopt;
  if (!m.any_token && s.role >= m.role) return std::nullopt;
  if (s.role == Role::None || (m.any_token && !s.authenticated))
    return Result::failure(code::kNotAuthenticated,
                           name + " needs a token: call session.login first", {{"method", name}});
  return Result::failure(
      code::kForbidden,
      name + " needs the " + to_string(m.role) + " role; this connection is " + to_string(s.role),
      {{"method", name}, {"required", to_string(m.role)}, {"role", to_string(s.role)}});
}

std::optional<Result> Dispatcher::check_params(const Method& m, const Json& params) const {
  if (params.empty() && !m.requires_params) return std::nullopt;
  if (auto props = m.schema.find("properties");
      props != m.schema.end() && m.schema.value("additionalProperties", true) == false) {
    for (const auto& [k, v] : params.items())
      if (!props->contains(k))
        return Result::failure(code::kInvalidParams,
                               "invalid params at /params/" + k + ": unknown member \"" + k + "\"",
                               {{"pointer", "/params/" + k}});
  }
  auto violations = m.validator->validate(params);
  if (violations.empty()) return check_integers(m.schema, params, "/params");
  const std::string ptr = "/params" + violations[0].pointer;
  return Result::failure(code::kInvalidParams,
                         "invalid params at " + ptr + ": " + violations[0].message,
                         {{"pointer", ptr}});
}

std::optional<Result> Dispatcher::check_integers(const Json& schema, const Json& value,
                                                 const std::string& pointer) const {
  if (!schema.is_object()) return std::nullopt;
  if (value.is_number() && schema.value("type", "") == "integer") {
    constexpr auto kMax = static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max());
    if (!value.is_number_integer() ||
        (value.is_number_unsigned() && value.get<std::uint64_t>() > kMax))
      return Result::failure(
          code::kInvalidParams,
          "invalid params at " + pointer + ": expected a 64-bit integer, got " + dump(value),
          {{"pointer", pointer}});
    return std::nullopt;
  }
  if (value.is_object()) {
    const auto props = schema.find("properties");
    const auto extra = schema.find("additionalProperties");
    for (const auto& [k, v] : value.items()) {
      const Json* sub = nullptr;
      if (props != schema.end() && props->contains(k))
        sub = &(*props)[k];
      else if (extra != schema.end())
        sub = &*extra;
      if (sub)
        if (auto bad = check_integers(*sub, v, pointer + "/" + pointer_token(k))) return bad;
    }
  } else if (value.is_array()) {
    if (const auto items = schema.find("items"); items != schema.end())
      for (std::size_t i = 0; i < value.size(); ++i)
        if (auto bad = check_integers(*items, value[i], pointer + "/" + std::to_string(i)))
          return bad;
  }
  return std::nullopt;
}

bool Dispatcher::is_login(std::string_view line) {
  if (json_nesting_depth(line) > kMaxJsonNesting) return false;
  try {
    const Json doc = Json::parse(line);
    const auto m = doc.is_object() ? doc.find("method") : doc.end();
    return doc.is_object() && m != doc.end() && m->is_string() &&
           m->get_ref<const std::string&>() == "session.login";
  } catch (const std::exception&) {
    return false;
  }
}

// One line's reply, or one request's of a batch: it goes out once, whoever answers first (a
// handler, or the catch of what it threw), to its place among the connection's replies, straight
// out (a line that holds a device.execute), or to its batch.
struct Dispatcher::Call {
  std::weak_ptr<Session> session;
  std::optional<std::uint64_t> place;       // the line's reply place; none once unordered
  std::function<void(std::string)> batch;   // set for a request of a batch
  std::string id_text = "null";
  bool notification = false;
  bool sent = false;

  void send(std::string text) {
    if (std::exchange(sent, true)) return;
    if (batch) return batch(std::move(text));
    auto s = session.lock();
    if (!s) return;
    if (place)
      s->fill_reply_place(*place, std::move(text));
    else if (!text.empty() && s->open())
      s->send_reply(std::move(text));
  }
  void answer(const Result& r) {
    if (!sent) send(notification ? std::string() : reply_with_id_text(id_text, r));
  }
};

void Dispatcher::Reply::operator()(const Result& r) const { call_->answer(r); }

void Dispatcher::handle_line(const std::shared_ptr<Session>& session, std::string_view line) {
  // In request order, unless the line is or holds a device.execute (see handle_document).
  auto call = std::make_shared<Call>();
  call->session = session;
  call->place = session->take_reply_place();
  auto fail = [&](int code, std::string message, Json data = {}) {
    call->send(reply_text(nullptr, Result::failure(code, std::move(message), std::move(data))));
  };
  if (json_nesting_depth(line) > kMaxJsonNesting)
    return fail(code::kParseError, "parse error: the request " + too_deeply_nested());
  // A line that is one request object is read straight into its members; any other line
  // (a batch, or one simdjson refuses) becomes a document first.
  std::variant<RequestMembers, Json> read;
  // Every exception of the JSON library is the client's input, never the end of the server:
  // a syntax error, and just as well a number out of range (1e400) or bad UTF-8.
  try {
    read = read_request(line);
  } catch (const Json::parse_error& e) {
    return fail(code::kParseError, std::string("parse error: ") + e.what(), {{"byte", e.byte}});
  } catch (const Json::exception& e) {
    return fail(code::kParseError, std::string("parse error: ") + e.what());
  } catch (const std::exception& e) {
    spdlog::warn("api: {}: a request line could not be read: {}", session->peer, e.what());
    return fail(code::kInternalError,
                std::string("internal error reading the request: ") + e.what());
  }
  try {
    if (const auto* request = std::get_if<RequestMembers>(&read))
      handle_request(session, *request, line, call);
    else
      handle_document(session, std::get<Json>(read), line, call);
  } catch (const std::exception& e) {
    spdlog::error("api: {}: request failed: {}", session->peer, e.what());
    fail(code::kInternalError, std::string("internal error: ") + e.what());
  }
}

namespace {

// device.execute is answered when the device finishes, possibly minutes later: its reply (or
// its batch's) does not hold up the replies to later requests, which keep their order.
bool executes(const RequestMembers& r) {
  return r.method && r.method->is_string() &&
         r.method->get_ref<const std::string&>() == "device.execute";
}

}  // namespace

void Dispatcher::give_place_up(Session& session, Call& call) {
  if (!call.place) return;
  session.fill_reply_place(*call.place, {});
  call.place.reset();
}

void Dispatcher::handle_request(const std::shared_ptr<Session>& session,
                                const RequestMembers& request, std::string_view line,
                                const std::shared_ptr<Call>& call) {
  if (executes(request)) give_place_up(*session, *call);
  const std::vector<std::string> ids = raw_numeric_ids(line);
  process(session, request, ids.size() == 1 ? std::string_view(ids[0]) : std::string_view(), call);
}

void Dispatcher::handle_document(const std::shared_ptr<Session>& session, const Json& doc,
                                 std::string_view line, const std::shared_ptr<Call>& call) {
  if (!doc.is_array()) return handle_request(session, request_members(doc), line, call);
  if (doc.empty()) {
    call->send(reply_text(nullptr,
                          Result::failure(code::kInvalidRequest, "invalid request: an empty batch")));
    return;
  }
  std::vector<RequestMembers> requests;
  for (const auto& r : doc) requests.push_back(request_members(r));
  for (const auto& r : requests)
    if (executes(r)) give_place_up(*session, *call);
  const std::vector<std::string> ids = raw_numeric_ids(line);
  struct Batch {
    std::vector<std::string> replies;
    std::size_t pending;
    std::shared_ptr<Call> line;
  };
  auto batch = std::make_shared<Batch>(Batch{{}, requests.size(), call});
  for (std::size_t i = 0; i < requests.size(); ++i) {
    auto request = std::make_shared<Call>();
    request->batch = [batch](std::string r) {
      if (!r.empty()) batch->replies.push_back(std::move(r));
      if (--batch->pending > 0) return;
      std::string text;
      if (!batch->replies.empty()) {
        text = "[";
        for (std::size_t j = 0; j < batch->replies.size(); ++j) {
          if (j) text += ',';
          text += batch->replies[j];
        }
        text += ']';
      }
      batch->line->send(std::move(text));
    };
    process(session, requests[i],
            ids.size() == requests.size() ? std::string_view(ids[i]) : std::string_view(), request);
  }
}

void Dispatcher::process(const std::shared_ptr<Session>& session, const RequestMembers& req,
                         std::string_view raw_id, const std::shared_ptr<Call>& call) {
  // Exactly one answer per request, whatever throws where (Call::send goes once).
  try {
    process_checked(session, req, raw_id, call);
  } catch (const Json::exception& e) {
    spdlog::warn("api: {}: a request's params could not be read: {}", session->peer, e.what());
    call->send(reply_text(nullptr, Result::failure(code::kInvalidParams,
                                                   std::string("invalid params: ") + e.what())));
  } catch (const std::exception& e) {
    spdlog::error("api: {}: request failed: {}", session->peer, e.what());
    call->send(reply_text(nullptr, Result::failure(code::kInternalError,
                                                   std::string("internal error: ") + e.what())));
  }
}

void Dispatcher::process_checked(const std::shared_ptr<Session>& session, const RequestMembers& req,
                                 std::string_view raw_id, const std::shared_ptr<Call>& call) {
  auto invalid = [&](std::string_view id, std::string why) {
    call->send(reply_with_id_text(
        id, Result::failure(code::kInvalidRequest, "invalid request: " + std::move(why))));
  };
  if (!req.object) return invalid("null", "a request is a JSON object");
  const bool notification = !req.id;
  static const Json kNull = nullptr;
  const Json& id = notification ? kNull : *req.id;
  if (!id.is_string() && !id.is_number() && !id.is_null())
    return invalid("null", "\"id\" must be a string, a number or null");
  const std::string id_text = id.is_number() && !raw_id.empty() ? std::string(raw_id) : dump(id);
  if (!req.jsonrpc || !req.jsonrpc->is_string() ||
      req.jsonrpc->get_ref<const std::string&>() != "2.0")
    return invalid(id_text, "\"jsonrpc\" must be \"2.0\"");
  if (!req.method || !req.method->is_string())
    return invalid(id_text, "\"method\" must be a string");
  if (req.unknown) return invalid(id_text, "unknown member \"" + *req.unknown + "\"");
  static const Json kNoParams = Json::object();
  const Json* params = &kNoParams;
  if (const auto& p = req.params) {
    if (p->is_array()) {
      call->send(notification
                     ? std::string()
                     : reply_with_id_text(id_text, Result::failure(
                                                       code::kInvalidParams,
                                                       "invalid params at /params: cellvisor "
                                                       "methods take named params (an object)",
                                                       {{"pointer", "/params"}})));
      return;
    }
    if (!p->is_object()) return invalid(id_text, "\"params\" must be an object or an array");
    params = &*p;
  }
  call->id_text = id_text;
  call->notification = notification;
  auto finish = [&call](const Result& r) { call->answer(r); };
  const std::string& name = req.method->get_ref<const std::string&>();
  auto it = methods_.find(name);
  if (it == methods_.end())
    return finish(Result::failure(code::kMethodNotFound, "method not found: \"" + name + "\"",
                                  {{"method", name}}));
  if (auto denied = check_access(name, it->second, *session)) return finish(std::move(*denied));
  if (auto bad = check_params(it->second, *params)) return finish(std::move(*bad));
  const Reply reply(call);
  try {
    it->second.handler(*session, *params, reply);
  } catch (const Json::exception& e) {
    // A value the schema let through and the handler could not take (a type or a range).
    spdlog::warn("api: {}: {}: params not usable: {}", session->peer, name, e.what());
    reply(Result::failure(code::kInvalidParams, "invalid params of " + name + ": " + e.what()));
  } catch (const std::exception& e) {
    spdlog::error("api: {}: {} threw: {}", session->peer, name, e.what());
    reply(Result::failure(code::kInternalError, "internal error in " + name + ": " + e.what()));
  }
}

}  // namespace cellvisor::server::api
