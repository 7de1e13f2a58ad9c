// Composing asynchronous CANopen requests: steps one after the other (stopping at the first
// failure), or all at once (done when the last one is, with the first failure seen).
#pragma once

#include <cellvisor/canopen/master.hpp>

#include <memory>
#include <optional>
#include <vector>

namespace cellvisor::canopen {

using Step = std::function<void(DoneHandler)>;

inline void run_steps(std::shared_ptr<std::vector<Step>> steps, std::size_t at, DoneHandler done) {
  if (at >= steps->size()) {
    done(Status::success());
    return;
  }
  (*steps)[at]([steps, at, done = std::move(done)](const Status& s) mutable {
    if (!s) {
      done(s);
      return;
    }
    run_steps(steps, at + 1, std::move(done));
  });
}

inline void run_steps(std::vector<Step> steps, DoneHandler done) {
  run_steps(std::make_shared<std::vector<Step>>(std::move(steps)), 0, std::move(done));
}

// Starts every step at once (nodes work in parallel); done once, after the last completes,
// with the first failure in step order, or success.
inline void run_parallel(std::vector<Step> steps, DoneHandler done) {
  if (steps.empty()) {
    done(Status::success());
    return;
  }
  struct Join {
    std::size_t left;
    std::vector<std::optional<Status>> results;
    DoneHandler done;
  };
  auto join = std::make_shared<Join>(Join{steps.size(), std::vector<std::optional<Status>>(steps.size()), std::move(done)});
  for (std::size_t i = 0; i < steps.size(); ++i) {
    steps[i]([join, i](const Status& s) {
      if (join->results[i]) return;  // a step that reports twice is counted once
      join->results[i] = s;
      if (--join->left > 0) return;
      for (const auto& r : join->results)
        if (!r->ok()) return join->done(*r);
      join->done(Status::success());
    });
  }
}

}  // namespace cellvisor::canopen
