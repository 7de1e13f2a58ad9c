#include "cellvisor/design/optimize.hpp"

#include <algorithm>
#include <atomic>
#include <boost/asio/post.hpp>
#include <boost/asio/thread_pool.hpp>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <exception>
#include <latch>
#include <map>
#include <mutex>
#include <optional>
#include <random>
#include <stdexcept>
#include <thread>
#include <unordered_map>

#include "cellvisor/kinematics/error.hpp"

namespace cellvisor::design {

namespace {

using Clock = std::chrono::steady_clock;

int worker_count(int requested) {
  if (requested > 0) return requested;
  return std::max(1u, std::thread::hardware_concurrency());
}

// The evaluations done so far: a cache by design key, the best `keep`, the budget, progress.
class Archive {
 public:
  Archive(const Evaluator& ev, const OptimizeOptions& opt, std::uint64_t default_budget)
      : ev_(ev), opt_(opt), start_(Clock::now()), last_progress_(start_) {
    budget_ = opt.budget ? opt.budget : default_budget;
  }

  // Looks a design up (a copy: another thread may insert meanwhile).
  std::optional<double> cached(const std::string& key) const {
    std::lock_guard lock(mutex_);
    auto it = cache_.find(key);
    if (it == cache_.end()) return std::nullopt;
    return it->second;
  }
  // Records an evaluation; returns its cost.
  double record(const Design& d, const std::string& key, Evaluation e) {
    std::lock_guard lock(mutex_);
    auto [it, fresh] = cache_.emplace(key, e.cost);
    if (!fresh) return it->second;
    ++evaluations_;
    const double cost = e.cost;
    if (best_.empty() || better(cost, key, best_.front())) evaluations_to_best_ = evaluations_;
    auto pos = std::find_if(best_.begin(), best_.end(),
                            [&](const Entry& b) { return better(cost, key, b); });
    if (pos != best_.end() || static_cast<int>(best_.size()) < opt_.keep) {
      best_.insert(pos, Entry{key, Candidate{d, std::move(e)}});
      if (static_cast<int>(best_.size()) > opt_.keep) best_.pop_back();
    }
    if (opt_.target_cost >= 0 && cost <= opt_.target_cost) reached_target_ = true;
    return cost;
  }
  bool exhausted() const {
    std::lock_guard lock(mutex_);
    return evaluations_ >= budget_ || reached_target_;
  }
  std::uint64_t evaluations() const {
    std::lock_guard lock(mutex_);
    return evaluations_;
  }
  double best_cost() const {
    std::lock_guard lock(mutex_);
    return best_.empty() ? 1e300 : best_.front().candidate.evaluation.cost;
  }
  std::optional<Design> best_design() const {
    std::lock_guard lock(mutex_);
    if (best_.empty()) return std::nullopt;
    return best_.front().candidate.design;
  }
  // From the caller's thread only.
  void progress() {
    if (!opt_.progress) return;
    const auto now = Clock::now();
    if (now - last_progress_ < std::chrono::seconds(1)) return;
    last_progress_ = now;
    opt_.progress(snapshot());
  }
  Progress snapshot() const {
    std::lock_guard lock(mutex_);
    Progress p;
    p.evaluations = evaluations_;
    p.seconds = std::chrono::duration<double>(Clock::now() - start_).count();
    if (!best_.empty()) {
      p.best_cost = best_.front().candidate.evaluation.cost;
      p.best = ev_.space().describe(best_.front().candidate.design);
    }
    return p;
  }
  OptimizeResult result(const std::string& method) const {
    std::lock_guard lock(mutex_);
    OptimizeResult r;
    r.method = method;
    for (const auto& b : best_) r.best.push_back(b.candidate);
    // A remote evaluation has no per-pose results or joint loads: evaluated again here.
    if (opt_.remote)
      for (Candidate& c : r.best) c.evaluation = ev_.evaluate_safely(c.design);
    r.evaluations = evaluations_;
    r.evaluations_to_best = evaluations_to_best_;
    r.seconds = std::chrono::duration<double>(Clock::now() - start_).count();
    return r;
  }
  std::uint64_t budget() const { return budget_; }

 private:
  struct Entry {
    std::string key;
    Candidate candidate;
  };
  // Ties go to the smaller key, so the answer does not depend on the order of evaluation.
  static bool better(double cost, const std::string& key, const Entry& b) {
    const double bc = b.candidate.evaluation.cost;
    return cost < bc || (cost == bc && key < b.key);
  }
  const Evaluator& ev_;
  const OptimizeOptions& opt_;
  mutable std::mutex mutex_;
  std::unordered_map<std::string, double> cache_;
  std::vector<Entry> best_;
  std::uint64_t evaluations_ = 0, evaluations_to_best_ = 0, budget_ = 0;
  bool reached_target_ = false;
  Clock::time_point start_, last_progress_;
};

// Evaluates a batch of designs on the pool, in parallel; records them in the batch's order so
// the archive does not depend on the number of workers. Returns the costs.
class BatchEvaluator {
 public:
  BatchEvaluator(const Evaluator& ev, Archive& archive, const OptimizeOptions& opt)
      : ev_(ev),
        archive_(archive),
        remote_(opt.remote.get()),
        workers_(remote_ ? remote_->count() : worker_count(opt.workers)) {
    if (workers_ > 1)
      pool_ = std::make_unique<boost::asio::thread_pool>(static_cast<std::size_t>(workers_));
  }
  ~BatchEvaluator() {
    if (pool_) pool_->join();
  }
  std::vector<double> run(const std::vector<Design>& designs) {
    const SearchSpace& space = ev_.space();
    std::vector<std::string> keys(designs.size());
    std::vector<double> costs(designs.size(), 0.0);
    std::vector<int> todo;
    std::map<std::string, std::size_t> first;  // a design twice in a batch is evaluated once
    for (std::size_t i = 0; i < designs.size(); ++i) {
      keys[i] = space.key(designs[i]);
      if (const auto c = archive_.cached(keys[i]))
        costs[i] = *c;
      else if (first.emplace(keys[i], i).second)
        todo.push_back(static_cast<int>(i));
    }
    std::vector<Evaluation> evals(todo.size());
    if (remote_ != nullptr && !todo.empty()) {
      // One contiguous share per remote evaluator, all sent at once.
      const std::size_t n = todo.size(), w = static_cast<std::size_t>(workers_);
      std::vector<std::exception_ptr> errors(w);
      auto share = [&](std::size_t k) {
        const std::size_t from = n * k / w, to = n * (k + 1) / w;
        std::vector<Design> part;
        for (std::size_t i = from; i < to; ++i)
          part.push_back(designs[static_cast<std::size_t>(todo[i])]);
        if (part.empty()) return;
        try {
          auto got = remote_->evaluate_on(static_cast<int>(k), part);
          for (std::size_t i = from; i < to; ++i) evals[i] = std::move(got.at(i - from));
        } catch (...) {
          errors[k] = std::current_exception();
        }
      };
      if (pool_) {
        std::latch done(static_cast<std::ptrdiff_t>(w));
        for (std::size_t k = 0; k < w; ++k)
          boost::asio::post(*pool_, [&, k] {
            share(k);
            done.count_down();
          });
        done.wait();
      } else {
        share(0);
      }
      for (auto& e : errors)
        if (e) std::rethrow_exception(e);
    } else if (pool_ && todo.size() > 1) {
      std::latch done(static_cast<std::ptrdiff_t>(todo.size()));
      for (std::size_t k = 0; k < todo.size(); ++k)
        boost::asio::post(*pool_, [&, k] {
          evals[k] = ev_.evaluate_safely(designs[static_cast<std::size_t>(todo[k])]);
          done.count_down();
        });
      done.wait();
    } else {
      for (std::size_t k = 0; k < todo.size(); ++k)
        evals[k] = ev_.evaluate_safely(designs[static_cast<std::size_t>(todo[k])]);
    }
    for (std::size_t k = 0; k < todo.size(); ++k) {
      const auto i = static_cast<std::size_t>(todo[k]);
      costs[i] = archive_.record(designs[i], keys[i], std::move(evals[k]));
    }
    for (std::size_t i = 0; i < designs.size(); ++i)
      if (const auto c = archive_.cached(keys[i])) costs[i] = *c;
    archive_.progress();
    return costs;
  }
  boost::asio::thread_pool* pool() { return pool_.get(); }
  int workers() const { return workers_; }

 private:
  const Evaluator& ev_;
  Archive& archive_;
  RemoteEvaluators* remote_;
  int workers_;
  std::unique_ptr<boost::asio::thread_pool> pool_;
};

// Random designs and local moves, shared by the GA, SA and the agents.
class Moves {
 public:
  explicit Moves(const SearchSpace& space) : space_(space), inv_(space.inventory()) {}

  Design random(std::mt19937_64& rng) const {
    for (int tries = 0; tries < 200; ++tries) {
      Design d;
      d.joints = std::uniform_int_distribution<int>(inv_.min_joints, inv_.max_joints)(rng);
      d.base = pick(static_cast<int>(space_.base_offsets().size()), rng);
      for (int i = 0; i < d.joints; ++i)
        randomise_stage(d.stages[static_cast<std::size_t>(i)], rng);
      d = space_.canonical(d);
      if (space_.check(d).ok) return d;
    }
    // A tight inventory refuses most designs drawn whole: draw stage by stage, each until the
    // chain so far keeps to the inventory and the series rules.
    for (int tries = 0; tries < 200; ++tries) {
      Design d;
      d.joints = std::uniform_int_distribution<int>(inv_.min_joints, inv_.max_joints)(rng);
      d.base = pick(static_cast<int>(space_.base_offsets().size()), rng);
      bool ok = true;
      for (int i = 0; i < d.joints && ok; ++i) {
        ok = false;
        for (int k = 0; k < 50 && !ok; ++k) {
          randomise_stage(d.stages[static_cast<std::size_t>(i)], rng);
          ok = space_.check_prefix(space_.canonical(d), i + 1).ok;
        }
      }
      d = space_.canonical(d);
      if (ok && space_.check(d).ok) return d;
    }
    throw std::runtime_error(
        "the search space has no valid design to start from (see the inventory)");
  }

  // One local move: swap a module, change a connector, turn a port angle, insert or remove a joint.
  Design neighbour(const Design& from, std::mt19937_64& rng) const {
    for (int tries = 0; tries < 100; ++tries) {
      Design d = from;
      const int kind =
          std::uniform_int_distribution<int>(0, space_.base_offsets().size() > 1 ? 5 : 4)(rng);
      const int s = std::uniform_int_distribution<int>(0, d.joints - 1)(rng);
      Stage& st = d.stages[static_cast<std::size_t>(s)];
      switch (kind) {
        case 0: {  // swap the joint module
          st.joint = static_cast<std::int8_t>(pick(static_cast<int>(space_.joints().size()), rng));
          if (!connector_fits(st))
            space_.set_connector(st, pick(space_.connector_options(st.joint), rng));
          break;
        }
        case 1:  // another connector
          if (s == d.joints - 1) continue;
          space_.set_connector(st, pick(space_.connector_options(st.joint), rng));
          break;
        case 2: {  // turn one bend's port angle
          if (s == d.joints - 1) continue;
          std::int8_t& b = std::uniform_int_distribution<int>(0, 1)(rng) ? st.bend_in : st.bend_out;
          if (b < 0) continue;
          b = static_cast<std::int8_t>(pick(space_.angles(), rng));
          break;
        }
        case 3: {  // insert a joint
          if (d.joints >= inv_.max_joints) continue;
          for (int k = d.joints; k > s; --k)
            d.stages[static_cast<std::size_t>(k)] = d.stages[static_cast<std::size_t>(k - 1)];
          ++d.joints;
          randomise_stage(d.stages[static_cast<std::size_t>(s)], rng);
          break;
        }
        case 5:  // move the base
          d.base = pick(static_cast<int>(space_.base_offsets().size()), rng);
          break;
        default: {  // remove a joint
          if (d.joints <= inv_.min_joints) continue;
          for (int k = s; k + 1 < d.joints; ++k)
            d.stages[static_cast<std::size_t>(k)] = d.stages[static_cast<std::size_t>(k + 1)];
          --d.joints;
          d.stages[static_cast<std::size_t>(d.joints)] = Stage{};
          if (d.joints > 0) {
            Stage& last_before = d.stages[static_cast<std::size_t>(std::max(0, d.joints - 2))];
            if (d.joints >= 2 && last_before.bend_out < 0 && last_before.straight < 0 &&
                last_before.bend_in < 0)
              space_.set_connector(last_before,
                                   pick(space_.connector_options(last_before.joint), rng));
          }
          break;
        }
      }
      // A connector that the former last stage never had.
      for (int k = 0; k + 1 < d.joints; ++k) {
        Stage& x = d.stages[static_cast<std::size_t>(k)];
        if (x.bend_out < 0 && x.straight < 0 && x.bend_in < 0)
          space_.set_connector(x, pick(space_.connector_options(x.joint), rng));
      }
      d = space_.canonical(d);
      if (!(d == from) && space_.check(d).ok) return d;
    }
    return random(rng);
  }

  // One-point crossover at a stage boundary.
  Design crossover(const Design& a, const Design& b, std::mt19937_64& rng) const {
    for (int tries = 0; tries < 20; ++tries) {
      Design c;
      const int cut =
          std::uniform_int_distribution<int>(1, std::max(1, std::min(a.joints, b.joints)))(rng);
      c.joints = std::uniform_int_distribution<int>(0, 1)(rng) ? a.joints : b.joints;
      c.base = std::uniform_int_distribution<int>(0, 1)(rng) ? a.base : b.base;
      for (int i = 0; i < c.joints; ++i) {
        const Design& src = i < cut ? a : b;
        c.stages[static_cast<std::size_t>(i)] =
            i < src.joints ? src.stages[static_cast<std::size_t>(i)]
                           : (i < a.joints ? a : b).stages[static_cast<std::size_t>(i)];
        if (c.stages[static_cast<std::size_t>(i)].joint < 0)
          randomise_stage(c.stages[static_cast<std::size_t>(i)], rng);
      }
      for (int k = 0; k + 1 < c.joints; ++k) {
        Stage& x = c.stages[static_cast<std::size_t>(k)];
        if (x.bend_out < 0 && x.straight < 0 && x.bend_in < 0)
          space_.set_connector(x, pick(space_.connector_options(x.joint), rng));
      }
      c = space_.canonical(c);
      if (space_.check(c).ok) return c;
    }
    return a;
  }

 private:
  static int pick(int n, std::mt19937_64& rng) {
    return std::uniform_int_distribution<int>(0, n - 1)(rng);
  }
  void randomise_stage(Stage& st, std::mt19937_64& rng) const {
    st.joint = static_cast<std::int8_t>(pick(static_cast<int>(space_.joints().size()), rng));
    space_.set_connector(st, pick(space_.connector_options(st.joint), rng));
  }
  bool connector_fits(const Stage& st) const {
    Stage probe = st;
    Design d;
    d.joints = 2;
    d.stages[0] = probe;
    d.stages[1].joint = 0;
    return space_.canonical(d).stages[0] == st;
  }
  const SearchSpace& space_;
  const Inventory& inv_;
};

// --- exhaustive with branch and bound -----------------------------------------------------------

class Exhaustive : public Optimizer {
 public:
  std::string name() const override { return "exhaustive"; }
  OptimizeResult run(const Evaluator& ev, const OptimizeOptions& opt) const override {
    Archive archive(ev, opt, ~std::uint64_t{0});
    BatchEvaluator batch(ev, archive, opt);
    const SearchSpace& space = ev.space();
    const Inventory& inv = space.inventory();
    constexpr std::size_t kBatch = 256;
    std::vector<Design> pending;
    bool stopped = false;
    // The incumbent is updated only between batches, so what is pruned does not depend on the
    // number of workers.
    double incumbent = 1e300;
    auto flush = [&] {
      if (pending.empty()) return;
      batch.run(pending);
      pending.clear();
      incumbent = archive.best_cost();
      if (archive.exhausted()) stopped = true;
    };
    for (int n = inv.min_joints; n <= inv.max_joints && !stopped; ++n) {
      if (ev.lower_bound(n, space.lightest_tool()) >= incumbent) break;  // every larger n as well
      space.enumerate(
          n,
          [&](const Design& d) {
            pending.push_back(d);
            if (pending.size() >= kBatch) flush();
            return !stopped;
          },
          [&](const Design& d, int stages) {
            return ev.lower_bound(n, space.prefix_mass(d, stages) + space.lightest_tool()) >=
                   incumbent;
          });
      flush();
    }
    OptimizeResult r = archive.result(name());
    r.certified = !stopped;
    return r;
  }
};

// --- genetic algorithm ------------------------------------------------------------------------

class Genetic : public Optimizer {
 public:
  std::string name() const override { return "ga"; }
  OptimizeResult run(const Evaluator& ev, const OptimizeOptions& opt) const override {
    Archive archive(ev, opt, 2000);
    BatchEvaluator batch(ev, archive, opt);
    Moves moves(ev.space());
    std::mt19937_64 rng(opt.seed);
    const std::size_t pop_size =
        static_cast<std::size_t>(std::clamp<std::uint64_t>(archive.budget() / 20, 8, 60));
    std::vector<Design> pop;
    for (std::size_t i = 0; i < pop_size; ++i) pop.push_back(moves.random(rng));
    std::vector<double> cost = batch.run(pop);
    std::uint64_t stale = 0, last = archive.evaluations();
    while (!archive.exhausted()) {
      std::vector<std::size_t> order(pop.size());
      for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
      std::stable_sort(order.begin(), order.end(),
                       [&](std::size_t a, std::size_t b) { return cost[a] < cost[b]; });
      std::vector<Design> next;
      next.push_back(pop[order[0]]);  // elitism
      if (pop.size() > 1) next.push_back(pop[order[1]]);
      auto tournament = [&]() -> const Design& {
        std::uniform_int_distribution<std::size_t> u(0, pop.size() - 1);
        const std::size_t a = u(rng), b = u(rng);
        return cost[a] <= cost[b] ? pop[a] : pop[b];
      };
      // When the population has converged (nothing new evaluated), immigrants keep it moving.
      const std::size_t immigrants = stale >= 2 ? pop_size / 4 : 0;
      for (std::size_t i = 0; i < immigrants && next.size() < pop_size; ++i)
        next.push_back(moves.random(rng));
      while (next.size() < pop_size) {
        Design child = std::uniform_real_distribution<double>(0, 1)(rng) < 0.7
                           ? moves.crossover(tournament(), tournament(), rng)
                           : tournament();
        const int mutations = 1 + (std::uniform_real_distribution<double>(0, 1)(rng) < 0.3 ? 1 : 0);
        for (int m = 0; m < mutations; ++m) child = moves.neighbour(child, rng);
        next.push_back(child);
      }
      pop = std::move(next);
      cost = batch.run(pop);
      stale = archive.evaluations() == last ? stale + 1 : 0;
      last = archive.evaluations();
      if (stale > 200) break;  // nothing new to find
    }
    return archive.result(name());
  }
};

// --- simulated annealing ----------------------------------------------------------------------

class Annealing : public Optimizer {
 public:
  std::string name() const override { return "sa"; }
  OptimizeResult run(const Evaluator& ev, const OptimizeOptions& opt) const override {
    Archive archive(ev, opt, 2000);
    BatchEvaluator batch(ev, archive, opt);
    Moves moves(ev.space());
    std::mt19937_64 rng(opt.seed);
    constexpr int kNeighbours = 4;  // per step, evaluated together (independent of the workers)
    Design current = moves.random(rng);
    double current_cost = batch.run({current})[0];
    const double t0 = 1.0, t1 = 0.005;
    std::uint64_t steps = 0;
    const std::uint64_t max_steps = archive.budget() * 20;
    while (!archive.exhausted() && steps < max_steps) {
      ++steps;
      const double frac = std::min(1.0, double(archive.evaluations()) / double(archive.budget()));
      const double T = t0 * std::pow(t1 / t0, frac);
      std::vector<Design> cand;
      for (int k = 0; k < kNeighbours; ++k) cand.push_back(moves.neighbour(current, rng));
      const auto costs = batch.run(cand);
      const std::size_t best =
          static_cast<std::size_t>(std::min_element(costs.begin(), costs.end()) - costs.begin());
      // On the logarithm of the cost: infeasible designs cost a million and more, feasible ones
      // a few thousand; the log puts both on one scale of relative change.
      const double delta = std::log(costs[best]) - std::log(current_cost);
      if (delta <= 0 || std::uniform_real_distribution<double>(0, 1)(rng) < std::exp(-delta / T)) {
        current = cand[best];
        current_cost = costs[best];
      }
      // A restart from the best now and then, so a walk lost among infeasible designs returns.
      if (steps % 50 == 0)
        if (auto b = archive.best_design(); b && archive.best_cost() < current_cost) {
          current = *b;
          current_cost = archive.best_cost();
        }
    }
    return archive.result(name());
  }
};

// --- the agent scheme -------------------------------------------------------------------------

class Agents : public Optimizer {
 public:
  std::string name() const override { return "agents"; }
  OptimizeResult run(const Evaluator& ev, const OptimizeOptions& opt) const override {
    Archive archive(ev, opt, 2000);
    const int workers = opt.remote ? opt.remote->count() : worker_count(opt.workers);
    const SearchSpace& space = ev.space();
    Moves moves(space);
    std::mt19937_64 master_rng(opt.seed);
    const int n_agents = 8;  // fixed, so the dispatch does not depend on the workers
    constexpr int kMovesPerJob = 6;

    struct Report {
      int agent;
      Design design;
      double cost;
      bool improved;
    };
    std::mutex mutex;
    std::condition_variable cv;
    std::deque<Report> reports;
    int in_flight = 0;
    std::atomic<bool> stop{false};

    // With remote evaluators, a job holds one of them (there are as many threads as
    // evaluators, so one is always free when a job starts).
    std::vector<int> free_remote;
    for (int w = 0; opt.remote && w < workers; ++w) free_remote.push_back(w);
    std::exception_ptr remote_error;
    auto evaluate = [&](const Design& d, int remote) {
      const std::string key = space.key(d);
      if (const auto c = archive.cached(key)) return *c;
      if (remote < 0) return archive.record(d, key, ev.evaluate_safely(d));
      return archive.record(d, key, std::move(opt.remote->evaluate_on(remote, {d}).at(0)));
    };
    // An agent's job: first-improvement hill climbing from its candidate.
    auto climb = [&](int agent, Design d, std::uint64_t job_seed, int remote) {
      std::mt19937_64 rng(job_seed);
      double c = evaluate(d, remote);
      bool improved = false;
      for (int m = 0; m < kMovesPerJob && !stop.load() && !archive.exhausted(); ++m) {
        Design n = moves.neighbour(d, rng);
        const double nc = evaluate(n, remote);
        if (nc < c) {
          d = n;
          c = nc;
          improved = true;
        }
      }
      return Report{agent, d, c, improved};
    };
    auto job = [&](int agent, Design d, std::uint64_t job_seed) {
      int remote = -1;
      if (opt.remote) {
        std::lock_guard lock(mutex);
        remote = free_remote.back();
        free_remote.pop_back();
      }
      Report r{agent, d, 1e300, false};
      try {
        r = climb(agent, d, job_seed, remote);
      } catch (...) {
        // A lost remote evaluator: the run stops and the error is raised from run().
        std::lock_guard lock(mutex);
        if (!remote_error) remote_error = std::current_exception();
        stop = true;
      }
      std::lock_guard lock(mutex);
      if (remote >= 0) free_remote.push_back(remote);
      reports.push_back(r);
      --in_flight;
      cv.notify_one();
    };

    boost::asio::thread_pool pool(static_cast<std::size_t>(workers));
    std::uint64_t jobs = 0;
    auto dispatch = [&](int agent, const Design& d) {
      const std::uint64_t s = opt.seed * 0x9e3779b97f4a7c15ULL + (++jobs);
      {
        std::lock_guard lock(mutex);
        ++in_flight;
      }
      if (workers == 1) {
        job(agent, d, s);
      } else {
        boost::asio::post(pool, [&job, agent, d, s] { job(agent, d, s); });
      }
    };
    std::vector<int> idle(n_agents, 0);
    for (int a = 0; a < n_agents; ++a) dispatch(a, moves.random(master_rng));
    while (true) {
      Report r;
      {
        std::unique_lock lock(mutex);
        cv.wait(lock, [&] { return !reports.empty() || in_flight == 0; });
        if (reports.empty()) break;
        r = reports.front();
        reports.pop_front();
      }
      archive.progress();
      if (archive.exhausted() || stop.load()) {
        stop = true;
        continue;  // collect the reports still in flight
      }
      // The master's share: an agent that stopped improving starts again from a variation of
      // the best design heard of, or (one time in three) from a fresh random design.
      Design next = r.design;
      idle[static_cast<std::size_t>(r.agent)] =
          r.improved ? 0 : idle[static_cast<std::size_t>(r.agent)] + 1;
      if (idle[static_cast<std::size_t>(r.agent)] >= 2) {
        idle[static_cast<std::size_t>(r.agent)] = 0;
        const auto best = archive.best_design();
        if (best && std::uniform_int_distribution<int>(0, 2)(master_rng) > 0)
          next = moves.neighbour(moves.neighbour(*best, master_rng), master_rng);
        else
          next = moves.random(master_rng);
      }
      dispatch(r.agent, next);
    }
    pool.join();
    if (remote_error) std::rethrow_exception(remote_error);
    return archive.result(name());
  }
};

}  // namespace

const std::vector<std::string>& optimizer_names() {
  static const std::vector<std::string> names{"exhaustive", "ga", "sa", "agents"};
  return names;
}

std::unique_ptr<Optimizer> make_optimizer(const std::string& method) {
  if (method == "exhaustive") return std::make_unique<Exhaustive>();
  if (method == "ga") return std::make_unique<Genetic>();
  if (method == "sa") return std::make_unique<Annealing>();
  if (method == "agents") return std::make_unique<Agents>();
  throw std::invalid_argument("unknown method \"" + method + "\" (exhaustive, ga, sa or agents)");
}

}  // namespace cellvisor::design
