#include <dlfcn.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <algorithm>
#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>
#include <cellvisor/server/plugin_registry.hpp>
#include <cstring>
#include <system_error>

namespace cellvisor::server {

namespace fs = std::filesystem;

PluginRegistry::~PluginRegistry() {
  // Devices must be gone before this point; unloading in reverse order keeps any
  // inter-plugin references (there should be none) valid as long as possible.
  for (auto it = handles_.rbegin(); it != handles_.rend(); ++it) dlclose(*it);
}

namespace {

// Asks the plugin's Asio, from a handler this thread runs, whether it sees the loop running
// (plugin.hpp: one Asio in the process).
bool shares_asio(const PluginDescriptor& d) {
  boost::asio::io_context io;
  bool shared = false;
  boost::asio::post(io, [&] { shared = d.shares_host_asio(io); });
  io.run();
  return shared;
}

}  // namespace

const LoadedPlugin& PluginRegistry::load(const fs::path& file) {
  const std::string where = file.string() + ": ";
  std::error_code ec;
  if (!fs::is_regular_file(file, ec)) throw PluginError(where + "no such plugin file");
  for (const auto& p : plugins_)
    if (fs::equivalent(p.file, file, ec)) return p;

  void* handle = dlopen(file.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (!handle) throw PluginError(where + "cannot load: " + dlerror());
  auto fail = [&](const std::string& why) -> PluginError {
    dlclose(handle);
    return PluginError(where + why);
  };

  dlerror();
  auto entry = reinterpret_cast<PluginEntry>(dlsym(handle, kPluginEntrySymbol));
  if (!entry)
    throw fail(std::string("not a cellvisor plugin: no symbol ") + kPluginEntrySymbol +
               " (declare it with CELLVISOR_PLUGIN)");
  const PluginDescriptor* d = nullptr;
  try {
    d = entry();
  } catch (const std::exception& e) {
    throw fail(std::string("plugin entry threw: ") + e.what());
  } catch (...) {
    throw fail("plugin entry threw a non-standard exception");
  }
  if (!d) throw fail("plugin entry returned no descriptor");
  if (d->abi_version < 4)
    throw fail(
        "ABI version " + std::to_string(d->abi_version) + ", this cellvisord needs " +
        std::to_string(kPluginAbiVersion) +
        ": since ABI 4 every device type declares the JSON Schema of its settings; rebuild the "
        "plugin against this SDK with a static settings_schema() in each device class "
        "(docs/plugin-guide.md, \"Settings\")");
  if (d->abi_version == 4)
    throw fail(
        "ABI version 4, this cellvisord needs " + std::to_string(kPluginAbiVersion) +
        ": since ABI 5 Device::query_outcome() "
        "takes the instruction and answers through a callback; rebuild the plugin against "
        "this SDK (docs/plugin-guide.md, \"After a restart\")");
  if (d->abi_version == 5)
    throw fail(
        "ABI version 5, this cellvisord needs " + std::to_string(kPluginAbiVersion) +
        ": since ABI 6 DeviceDescription carries a `model` (what a viewer draws, or null), which "
        "changes its layout; rebuild the plugin against this SDK (docs/plugin-guide.md)");
  if (d->abi_version != kPluginAbiVersion)
    throw fail("ABI version " + std::to_string(d->abi_version) + ", this cellvisord needs " +
               std::to_string(kPluginAbiVersion) + " (rebuild the plugin against this SDK)");
  if (!d->name || !d->types || d->type_count == 0)
    throw fail("descriptor declares no device types");
  if (!d->shares_host_asio)
    throw fail("descriptor lacks shares_host_asio (declare it with CELLVISOR_PLUGIN)");
  if (!shares_asio(*d))
    throw fail(
        "its Boost.Asio keeps a private copy of Asio's per-thread state, so its timers and sockets "
        "would crash this process; build it with cellvisor_add_plugin (no version script or "
        "-Bsymbolic that keeps its symbols to itself) and load it into a program linked with "
        "--export-dynamic (docs/plugin-guide.md, \"One Asio in the process\")");

  LoadedPlugin info{fs::absolute(file),
                    d->name,
                    d->version ? d->version : "",
                    d->sdk_version ? d->sdk_version : "",
                    {}};
  for (std::size_t i = 0; i < d->type_count; ++i) {
    const DeviceType& t = d->types[i];
    if (!t.type || !*t.type || !t.create || !t.destroy || !t.settings_schema)
      throw fail("device type entry " + std::to_string(i) + " is incomplete");
    if (auto it = types_.find(t.type); it != types_.end())
      throw fail(std::string("device type \"") + t.type + "\" is already provided by " +
                 plugins_[it->second.plugin].file.string());
    if (std::find(info.types.begin(), info.types.end(), t.type) != info.types.end())
      throw fail(std::string("device type \"") + t.type + "\" is declared twice");
    info.types.emplace_back(t.type);
  }
  // Asked once: the schemas are the plugin's word on what its devices accept.
  std::vector<std::pair<Json, Json>> declared;
  for (std::size_t i = 0; i < d->type_count; ++i) {
    const DeviceType& t = d->types[i];
    const std::string which = std::string("device type \"") + t.type + "\": ";
    Json schema, instructions;
    try {
      schema = t.settings_schema();
      instructions = t.instructions ? t.instructions() : Json();
    } catch (const std::exception& e) {
      throw fail(which + "declaring its settings threw: " + e.what());
    } catch (...) {
      throw fail(which + "declaring its settings threw a non-standard exception");
    }
    if (!schema.is_object() || (schema.contains("type") && schema["type"] != "object"))
      throw fail(which + "its settings schema is not a JSON Schema of an object");
    if (!instructions.is_null() && !instructions.is_array())
      throw fail(which + "its instructions are not an array");
    declared.emplace_back(std::move(schema), std::move(instructions));
  }
  const std::size_t index = plugins_.size();
  for (std::size_t i = 0; i < d->type_count; ++i)
    types_[d->types[i].type] =
        Entry{&d->types[i], index, std::move(declared[i].first), std::move(declared[i].second)};
  plugins_.push_back(std::move(info));
  handles_.push_back(handle);
  return plugins_.back();
}

namespace {

bool writable_by_everyone(const fs::path& p) {
  std::error_code ec;
  const auto perms = fs::status(p, ec).permissions();
  return !ec && (perms & fs::perms::others_write) != fs::perms::none;
}

}  // namespace

// Every file of a plugin folder is accounted for in the log: debug for what is expected there
// (other files, a plugin already loaded), warn for what looks like a plugin but is not loaded.
std::vector<std::string> PluginRegistry::load_directories(const std::vector<fs::path>& dirs) {
  std::vector<std::string> errors;
  for (const auto& dir : dirs) {
    std::error_code ec;
    const auto st = fs::status(dir, ec);
    if (!fs::exists(st)) {
      spdlog::warn("plugin folder {} does not exist; no plugins loaded from it", dir.string());
      continue;
    }
    if (!fs::is_directory(st)) {
      spdlog::warn("plugin folder {} is not a folder; no plugins loaded from it", dir.string());
      continue;
    }
    // Anyone who can add a file there can run code in cellvisord.
    if (writable_by_everyone(dir)) {
      errors.push_back(dir.string() + ": the plugin folder is writable by every user; none of its plugins is loaded"
                                      " (chmod o-w " + dir.string() + ")");
      continue;
    }
    std::vector<fs::path> files;
    for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
      const fs::path& path = it->path();
      const auto name = path.filename().string();
      if (path.extension() != ".so") {
        spdlog::debug("plugin scan: {}: skipped, not a .so file", path.string());
      } else if (name.rfind("cellvisor_", 0) != 0) {
        spdlog::warn("plugin scan: {}: not loaded: plugin files are named cellvisor_<name>.so (a MODULE library "
                     "needs PREFIX \"\" and OUTPUT_NAME cellvisor_<name>, or cellvisor_add_plugin(); see "
                     "docs/plugin-guide.md)",
                     path.string());
      } else if (std::error_code e; !fs::is_regular_file(it->status(e))) {
        spdlog::warn("plugin scan: {}: not loaded: not a regular file", path.string());
      } else {
        files.push_back(path);
      }
    }
    if (ec) errors.push_back(dir.string() + ": cannot list the plugin folder: " + ec.message());
    std::sort(files.begin(), files.end());
    for (const auto& f : files) {
      if (writable_by_everyone(f)) {
        errors.push_back(f.string() + ": writable by every user; not loaded (chmod o-w " + f.string() + ")");
        continue;
      }
      const bool known = std::any_of(plugins_.begin(), plugins_.end(), [&](const LoadedPlugin& p) {
        std::error_code e;
        return fs::equivalent(p.file, f, e);
      });
      if (known) {
        spdlog::debug("plugin scan: {}: already loaded", f.string());
        continue;
      }
      try {
        const LoadedPlugin& p = load(f);
        std::string types;
        for (const auto& t : p.types) types += (types.empty() ? "" : ", ") + t;
        spdlog::debug("plugin scan: {}: loaded {} {} (device types: {})", f.string(), p.name, p.version, types);
      } catch (const PluginError& e) {
        errors.emplace_back(e.what());
      }
    }
  }
  return errors;
}

std::vector<std::string> PluginRegistry::types() const {
  std::vector<std::string> out;
  for (const auto& [name, entry] : types_) out.push_back(name);
  return out;
}

const LoadedPlugin& PluginRegistry::plugin_of(const std::string& type) const {
  auto it = types_.find(type);
  if (it == types_.end()) throw PluginError("no plugin provides device type \"" + type + "\"");
  return plugins_[it->second.plugin];
}

const Json& PluginRegistry::settings_schema(const std::string& type) const {
  auto it = types_.find(type);
  if (it == types_.end()) throw PluginError("no plugin provides device type \"" + type + "\"");
  return it->second.settings_schema;
}

const Json& PluginRegistry::type_instructions(const std::string& type) const {
  auto it = types_.find(type);
  if (it == types_.end()) throw PluginError("no plugin provides device type \"" + type + "\"");
  return it->second.instructions;
}

Json PluginRegistry::describe_types(const std::string& type) const {
  if (!type.empty() && !types_.contains(type))
    throw PluginError("no plugin provides device type \"" + type + "\"");
  Json out = Json::array();
  for (const auto& [name, entry] : types_) {
    if (!type.empty() && name != type) continue;
    const LoadedPlugin& p = plugins_[entry.plugin];
    out.push_back({{"type", name},
                   {"plugin", p.name},
                   {"version", p.version},
                   {"settings_schema", entry.settings_schema},
                   {"instructions", entry.instructions}});
  }
  return out;
}

DevicePtr PluginRegistry::create(const std::string& type) const {
  auto it = types_.find(type);
  if (it == types_.end()) throw PluginError("no plugin provides device type \"" + type + "\"");
  const DeviceType& t = *it->second.type;
  Device* device = nullptr;
  try {
    device = t.create();
  } catch (const std::exception& e) {
    throw PluginError(plugins_[it->second.plugin].file.string() + ": creating a \"" + type +
                      "\" device threw: " + e.what());
  } catch (...) {
    throw PluginError(plugins_[it->second.plugin].file.string() + ": creating a \"" + type +
                      "\" device threw a non-standard exception");
  }
  if (!device)
    throw PluginError(plugins_[it->second.plugin].file.string() + ": factory of \"" + type +
                      "\" returned no device");
  return DevicePtr(device, t.destroy);
}

std::vector<fs::path> PluginRegistry::default_directories() {
  std::error_code ec;
  fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (ec) return {};
  const fs::path prefix = exe.parent_path().parent_path();
  return {prefix / CELLVISOR_PLUGIN_REL_DIR};
}

}  // namespace cellvisor::server
