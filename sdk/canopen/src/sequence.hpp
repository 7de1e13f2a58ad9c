// Runs asynchronous steps one after the other, stopping at the first failure.
#pragma once

#include <cellvisor/canopen/master.hpp>

#include <memory>
#include <vector>

namespace cellvisor::canopen::detail {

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

}  // namespace cellvisor::canopen::detail
