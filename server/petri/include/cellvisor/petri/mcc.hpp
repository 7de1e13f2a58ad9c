// The Model Checking Contest's property XML (http://mcc.lip6.fr/): ReachabilityCardinality,
// ReachabilityFireability, CTLCardinality, CTLFireability and UpperBounds formulas over a
// P/T net, and answers in the contest's output format.
#pragma once

#include <cellvisor/petri/analysis.hpp>
#include <cellvisor/petri/property.hpp>
#include <string>
#include <string_view>
#include <vector>

namespace cellvisor::petri {

struct MccProperty {
  std::string id;
  bool is_bound = false;        // an UpperBounds <place-bound>
  Formula formula;              // otherwise
  std::vector<PlaceId> places;  // the places of a place-bound, summed
};

// Parses a <property-set>; places and transitions are looked up by name (read_pnml names a
// node by its <name> text, or its id without one; the contest's models have the same for both).
// Errors (PropertyError) name the property's id. LTL path formulas are refused.
std::vector<MccProperty> read_mcc_properties(const Net& net, std::string_view xml);
std::vector<MccProperty> read_mcc_properties_file(const Net& net, const std::string& path);

// One line per property: "FORMULA <id> TRUE|FALSE|<bound> TECHNIQUES EXPLICIT ...", or
// "FORMULA <id> CANNOT_COMPUTE" with the limit when the search was cut short.
std::vector<std::string> mcc_answers(const Net& net, const std::vector<MccProperty>& properties,
                                     const AnalysisOptions& options = {});

}  // namespace cellvisor::petri
