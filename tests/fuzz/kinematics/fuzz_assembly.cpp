// Fuzz target: the assembly (Assembly Incidence Matrix) loader on an assembly JSON from bytes,
// against the bundled module catalog. Text that is not JSON is the caller's parse error; JSON the
// loader does not accept must be a KinematicsError naming where; anything else is a finding. An
// accepted assembly must give its incidence matrix.
#include <cellvisor/kinematics/assembly.hpp>
#include <cellvisor/kinematics/catalog.hpp>
#include <cellvisor/kinematics/error.hpp>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

using namespace cellvisor::kinematics;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const ModuleCatalog catalog =
      ModuleCatalog::load_file(std::string(CELLVISOR_SOURCE_DIR) + "/cells/modules/catalog.json");
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  const nlohmann::json doc = nlohmann::json::parse(text, nullptr, false);
  if (doc.is_discarded()) return 0;
  try {
    const AssemblyIncidenceMatrix a =
        AssemblyIncidenceMatrix::from_json(doc, catalog, "fuzz/assembly.json");
    (void)a.incidence();
  } catch (const KinematicsError&) {
  }
  return 0;
}
