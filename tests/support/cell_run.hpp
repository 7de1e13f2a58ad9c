// A cell file run to its end by the real cellvisord, for the tests of the bundled cells (needs
// CELLVISOR_BINARY_DIR, which every cellvisor_gtest defines).
#pragma once

#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "support/run.hpp"

namespace cellvisor::test {

// A cell file run by cellvisord as a separate process in virtual time from start to its end
// (--autostart --exit-when-complete; no API), with `extra` arguments after the cell: its exit
// code and output, its summary (--summary-json) and every event (--event-log). `scratch` names
// the files beside which they are written.
struct CellRun : RunResult {
  nlohmann::json summary;
  std::vector<nlohmann::json> events;
};
inline CellRun run_cell(const std::string& cell, const std::string& extra,
                        const std::string& scratch) {
  const std::string log = scratch + ".events.jsonl", summary = scratch + ".summary.json";
  std::remove(log.c_str());
  std::remove(summary.c_str());
  CellRun r;
  static_cast<RunResult&>(r) =
      run(std::string(CELLVISOR_BINARY_DIR) + "/bin/cellvisord " + cell +
              " --no-api --virtual-time --autostart --exit-when-complete --log-level warn" +
              " --event-log " + log + " --summary-json " + summary + " " + extra,
          scratch);
  const std::string text = read_file(summary);
  if (!text.empty()) r.summary = nlohmann::json::parse(text);
  r.events = read_json_lines(log);
  return r;
}

}  // namespace cellvisor::test
