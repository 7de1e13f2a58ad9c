// Fuzz target: the module catalog loader on a catalog JSON from bytes. Text that is not JSON is
// the caller's parse error; JSON the loader does not accept must be a KinematicsError naming
// where; anything else (another exception, a crash, a sanitizer report) is a finding.
#include <cellvisor/kinematics/catalog.hpp>
#include <cellvisor/kinematics/error.hpp>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string_view>

using namespace cellvisor::kinematics;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  const nlohmann::json doc = nlohmann::json::parse(text, nullptr, false);
  if (doc.is_discarded()) return 0;
  try {
    const ModuleCatalog c = ModuleCatalog::from_json(doc, "fuzz/catalog.json");
    for (const auto& [name, m] : c.modules()) {
      (void)m.mass();
      for (const auto& p : m.ports) (void)m.find_port(p.name);
    }
  } catch (const KinematicsError&) {
  }
  return 0;
}
