// The steps of a run as its events tell them (cellvisord --event-log, or the API's events): per
// workpiece and transition, when each started and completed, and a check of their order.
#pragma once

#include <gtest/gtest.h>

#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace cellvisor::test {

struct Span {
  double start = -1, end = -1;
};
using Spans = std::map<int, std::map<std::string, Span>>;  // workpiece -> transition -> span

// Per workpiece and transition, when its step started and completed.
inline Spans spans_of(const std::vector<nlohmann::json>& events) {
  Spans by_wp;
  for (const auto& e : events) {
    if (!e.contains("workpiece") || !e.contains("transition")) continue;
    auto& s = by_wp[e["workpiece"].get<int>()][e["transition"].get<std::string>()];
    if (e["kind"] == "step.start") s.start = e["time"].get<double>();
    if (e["kind"] == "step.complete") s.end = e["time"].get<double>();
  }
  return by_wp;
}

// Every workpiece ran each step of `order`, one after the other (a step starts once the one
// before it has completed). Call it with ASSERT_NO_FATAL_FAILURE.
inline void expect_in_order(const Spans& spans, const std::vector<std::string>& order) {
  for (const auto& [wp, s] : spans)
    for (std::size_t i = 0; i < order.size(); ++i) {
      ASSERT_TRUE(s.contains(order[i])) << "workpiece " << wp << " missing " << order[i];
      const Span& cur = s.at(order[i]);
      EXPECT_GE(cur.end, cur.start) << order[i];
      if (i > 0) {
        EXPECT_GE(cur.start, s.at(order[i - 1]).end) << "workpiece " << wp << ": " << order[i];
      }
    }
}

}  // namespace cellvisor::test
