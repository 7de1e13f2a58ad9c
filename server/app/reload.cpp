#include "reload.hpp"

#include <spdlog/spdlog.h>

#include <boost/asio/post.hpp>

namespace cellvisor::server {

struct CellReloader::Job {
  ParameterOverrides params;
  Cell cell;
  Done done;
  std::vector<std::string> warnings;
  std::optional<CellDraft> refused;  // the cell has problems
  bool loaded = false;
  std::optional<petri::AnalysisReport> report;
  std::string failure;  // the analysis threw
};

// Answers a reload, and says in the log why one was refused.
static void answer(const CellReloader::Done& done, ReloadResult r) {
  if (!r.ok && !r.diagnostics.empty())
    spdlog::warn("cell.reload refused, the cell in use is unchanged: {} problem(s), first {}", r.diagnostics.size(),
                 r.diagnostics.front().to_string());
  else if (!r.ok)
    spdlog::warn("cell.reload refused: {}", r.busy ? "another reload is still being checked" : r.error);
  done(std::move(r));
}

CellReloader::CellReloader(boost::asio::io_context& io, Supervisor& sup, PluginRegistry& plugins,
                           ReloadSettings settings)
    : io_(io), sup_(sup), plugins_(plugins), settings_(std::move(settings)) {}

CellReloader::~CellReloader() {
  cancel_ = true;
  if (worker_.joinable()) worker_.join();
}

void CellReloader::reload(const ParameterOverrides& params, Done done) {
  ReloadResult refused;
  refused.state = sup_.state();
  refused.generation = sup_.generation();
  if (job_) {
    refused.busy = true;
    return answer(done, refused);
  }
  // Fail fast; Supervisor::reload asks again once the analysis is done.
  if (auto why = sup_.reload_refusal()) {
    refused.error = *why;
    return answer(done, refused);
  }
  auto job = std::make_shared<Job>();
  job->done = std::move(done);
  // Plugins already loaded stay (their devices may still exist); new files are loaded.
  for (const auto& e : plugins_.load_directories(settings_.plugin_directories)) {
    spdlog::warn("plugin refused: {}", e);
    job->warnings.push_back("plugin refused: " + e);
  }
  job->params = settings_.params;
  for (const auto& [name, value] : params) job->params[name] = value;
  if (worker_.joinable()) worker_.join();  // the thread of the last reload, already finished
  job_ = job;
  work_.emplace(io_.get_executor());
  // Reading the files is on the worker too: a slow disk or a file that is not what it claims
  // must not stop the supervisor and the API meanwhile.
  worker_ = std::thread([this, job] {
    try {
      CellDraft draft = inspect_cell_file(settings_.file, job->params, settings_.patches);
      if (!draft.diagnostics.empty()) {
        job->refused = std::move(draft);
      } else {
        job->cell = std::move(draft.cell);
        job->loaded = true;
        if (!cancel_) job->report = analyse_cell(job->cell, settings_.limits, &cancel_);
      }
    } catch (const std::exception& e) {
      job->failure = e.what();
    } catch (...) {
      job->failure = "a non-standard exception";
    }
    boost::asio::post(io_, [this, job] { finish(job); });
  });
}

void CellReloader::finish(const std::shared_ptr<Job>& job) {
  job_.reset();
  work_.reset();
  if (cancel_) return;
  ReloadResult r;
  r.state = sup_.state();
  r.generation = sup_.generation();
  r.warnings = std::move(job->warnings);
  if (job->refused) {
    // The devices of what could be read are checked here, on the supervisor's thread where
    // devices live, as at start: the answer holds every independent problem.
    r.diagnostics = every_problem(plugins_, std::move(*job->refused));
    return answer(job->done, std::move(r));
  }
  const std::string file = settings_.file.string();
  if (!job->report) {
    r.diagnostics.push_back({file, job->loaded ? "/net" : "",
                             (job->loaded ? "the net analysis failed: " : "the cell did not load: ") + job->failure});
    return answer(job->done, std::move(r));
  }
  const std::string unsound = unsoundness(*job->report);
  if (!unsound.empty()) {
    if (!settings_.allow_unsound) {
      r.diagnostics.push_back(
          {file, "/net", unsound + "; refusing to run it (cellvisord --allow-unsound overrides)"});
      return answer(job->done, std::move(r));
    }
    spdlog::warn("reloading an unsound cell: {}", unsound);
    r.warnings.push_back("the net is not sound: " + unsound);
  }
  if (auto open = unproved(*job->report); !open.empty()) {
    spdlog::warn("net analysis did not prove {}", open);
    r.warnings.push_back("the net analysis did not prove " + open);
  }
  auto warnings = std::move(r.warnings);
  try {
    r = sup_.reload(std::move(job->cell), job->report->to_json());
  } catch (const std::exception& e) {
    // This runs in a handler of its own: nothing above would catch it for the client.
    spdlog::error("cell.reload failed: {}", e.what());
    r.diagnostics.push_back({file, "", std::string("the reload failed: ") + e.what()});
  }
  r.warnings = std::move(warnings);
  answer(job->done, std::move(r));
}

}  // namespace cellvisor::server
