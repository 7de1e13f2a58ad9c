// Fuzz target: the cell loader, schema and semantic checks on a cell JSON from bytes. Whatever
// the bytes, the loader either returns a cell or throws CellError with located diagnostics;
// any other exception, a crash or a sanitizer report is a finding. A cell it accepts must also
// come back from inspect_cell with no diagnostics, and its net must run a few steps.
#include <cellvisor/petri/net.hpp>
#include <cellvisor/server/cell.hpp>
#include <cellvisor/server/diagnostic.hpp>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

using namespace cellvisor;
using namespace cellvisor::server;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  // A folder that does not exist: files the cell names by relative path are not found, and
  // every such problem is a diagnostic like any other.
  const std::string file = "/nonexistent-cellvisor-fuzz/cell.json";
  const CellDraft draft = inspect_cell(text, file);
  Cell cell;
  try {
    cell = parse_cell(text, file);
  } catch (const CellError& e) {
    if (e.diagnostics().empty()) {
      std::fputs("fuzz: CellError without a diagnostic\n", stderr);
      std::abort();
    }
    return 0;
  }
  if (!draft.diagnostics.empty()) {
    std::fputs("fuzz: parse_cell accepted what inspect_cell refused\n", stderr);
    std::abort();
  }
  if (cell.places.size() != cell.net.place_count() ||
      cell.transitions.size() != cell.net.transition_count()) {
    std::fputs("fuzz: the cell's place or transition tables disagree with its net\n", stderr);
    std::abort();
  }
  for (const auto& e : cell.events)
    if (e.place && *e.place >= cell.net.place_count()) std::abort();
  petri::PetriNet pn(cell.net);
  for (int step = 0; step < 32; ++step) {
    const auto t = pn.next_enabled();
    if (!t) break;
    try {
      if (cell.net.transition(*t).task) {
        pn.start(*t);
        pn.complete(*t);
      } else {
        pn.fire(*t);
      }
    } catch (const petri::NetError&) {
      break;  // a count would pass 32 bits: refused
    }
    (void)cell.is_final(pn.marking());
  }
  return 0;
}
