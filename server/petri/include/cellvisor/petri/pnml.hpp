// PNML (ISO/IEC 15909-2) import and export of Place/Transition nets
// (http://www.pnml.org/version-2009/grammar/ptnet). What cellvisor adds to a P/T net
// (capacities, resource places, priorities, task transitions, inhibitor and fail arcs) travels
// in <toolspecific tool="cellvisor"> elements, which other tools ignore; inhibitor arcs written
// by other tools are read in the forms listed in docs/petri.md. Anything a P/T net cannot
// express faithfully (another net type, high-level inscriptions, reset arcs) is refused with a
// PnmlError naming the construct.
#pragma once

#include <cellvisor/petri/net.hpp>
#include <map>
#include <string>
#include <string_view>

namespace cellvisor::petri {

class PnmlError : public NetError {
 public:
  using NetError::NetError;
};

struct PnmlPosition {
  double x = 0;
  double y = 0;
};

struct PnmlOptions {
  std::string net_id = "net";
  std::string name;  // the net's <name>; none when empty
  // Optional layout, by place / transition name.
  std::map<std::string, PnmlPosition, std::less<>> place_positions;
  std::map<std::string, PnmlPosition, std::less<>> transition_positions;
};

// Parses a PNML document holding one P/T net; pages are flattened and reference nodes
// resolved. Node names are the <name> texts where given, else the PNML ids.
Net read_pnml(std::string_view xml);
// The same from a file; error messages start with the path.
Net read_pnml_file(const std::string& path);

std::string write_pnml(const Net& net, const PnmlOptions& options = {});

}  // namespace cellvisor::petri
