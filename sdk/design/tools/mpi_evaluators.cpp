#include "mpi_evaluators.hpp"

#include <mpi.h>

#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

namespace cellvisor::design::mpi {

namespace {

// Rank 0 -> worker: designs to evaluate, or stop. Worker -> rank 0: the evaluations.
constexpr int kTagEvaluate = 1;
constexpr int kTagStop = 2;
constexpr int kTagResult = 3;

// Every rank runs the same binary, so a design travels as its bytes.
static_assert(std::is_trivially_copyable_v<Design>);

class Writer {
 public:
  template <class T>
  void put(const T& v) {
    static_assert(std::is_trivially_copyable_v<T>);
    const auto* p = reinterpret_cast<const char*>(&v);
    bytes.insert(bytes.end(), p, p + sizeof(T));
  }
  void put_string(const std::string& s) {
    put(static_cast<std::uint32_t>(s.size()));
    bytes.insert(bytes.end(), s.begin(), s.end());
  }
  std::vector<char> bytes;
};

class Reader {
 public:
  explicit Reader(const std::vector<char>& b) : b_(b) {}
  template <class T>
  T get() {
    static_assert(std::is_trivially_copyable_v<T>);
    need(sizeof(T));
    T v;
    std::memcpy(&v, b_.data() + at_, sizeof(T));
    at_ += sizeof(T);
    return v;
  }
  std::string get_string() {
    const auto n = get<std::uint32_t>();
    need(n);
    std::string s(b_.data() + at_, n);
    at_ += n;
    return s;
  }

 private:
  void need(std::size_t n) const {
    if (at_ + n > b_.size()) throw std::runtime_error("a truncated message between MPI ranks");
  }
  const std::vector<char>& b_;
  std::size_t at_ = 0;
};

// The verdict, cost and terms of an evaluation (not the per-pose results and loads).
void put(Writer& w, const Evaluation& e) {
  w.put(static_cast<std::uint8_t>(e.feasible));
  w.put_string(e.reason);
  w.put(e.cost);
  w.put(static_cast<std::int32_t>(e.actuators));
  w.put(e.mass);
  w.put(e.min_manipulability);
  w.put(e.torque_ratio);
  w.put(static_cast<std::int32_t>(e.poses_reached));
  for (double t : {e.term_actuators, e.term_mass, e.term_dexterity, e.term_torque}) w.put(t);
}

Evaluation get_evaluation(Reader& r) {
  Evaluation e;
  e.feasible = r.get<std::uint8_t>() != 0;
  e.reason = r.get_string();
  e.cost = r.get<double>();
  e.actuators = r.get<std::int32_t>();
  e.mass = r.get<double>();
  e.min_manipulability = r.get<double>();
  e.torque_ratio = r.get<double>();
  e.poses_reached = r.get<std::int32_t>();
  for (double* t : {&e.term_actuators, &e.term_mass, &e.term_dexterity, &e.term_torque})
    *t = r.get<double>();
  return e;
}

// A message of any size: its length from a matched probe, so another thread cannot take it.
std::vector<char> receive(int source, int tag, MPI_Status& status) {
  MPI_Message message;
  MPI_Mprobe(source, tag, MPI_COMM_WORLD, &message, &status);
  int n = 0;
  MPI_Get_count(&status, MPI_BYTE, &n);
  std::vector<char> b(static_cast<std::size_t>(n));
  MPI_Mrecv(b.data(), n, MPI_BYTE, &message, MPI_STATUS_IGNORE);
  return b;
}

class Ranks : public RemoteEvaluators {
 public:
  Ranks(int size, bool concurrent) : workers_(size - 1), concurrent_(concurrent) {}
  ~Ranks() override {
    for (int r = 1; r <= workers_; ++r) MPI_Send(nullptr, 0, MPI_BYTE, r, kTagStop, MPI_COMM_WORLD);
  }
  int count() const override { return workers_; }
  std::vector<Evaluation> evaluate_on(int w, const std::vector<Design>& designs) override {
    if (w < 0 || w >= workers_)
      throw std::out_of_range("no MPI rank for evaluator " + std::to_string(w));
    std::unique_lock<std::mutex> lock(mutex_, std::defer_lock);
    if (!concurrent_) lock.lock();  // MPI without MPI_THREAD_MULTIPLE: one exchange at a time
    const int rank = w + 1;
    const auto bytes = static_cast<int>(designs.size() * sizeof(Design));
    MPI_Send(designs.data(), bytes, MPI_BYTE, rank, kTagEvaluate, MPI_COMM_WORLD);
    MPI_Status status;
    const std::vector<char> b = receive(rank, kTagResult, status);
    Reader r(b);
    std::vector<Evaluation> out;
    out.reserve(designs.size());
    for (std::size_t i = 0; i < designs.size(); ++i) out.push_back(get_evaluation(r));
    return out;
  }

 private:
  int workers_;
  bool concurrent_;
  std::mutex mutex_;
};

int thread_level = MPI_THREAD_SINGLE;

}  // namespace

bool launched() {
  const char* size = std::getenv("OMPI_COMM_WORLD_SIZE");
  return size != nullptr && *size != '\0';
}

Session::Session(int& argc, char**& argv) {
  MPI_Init_thread(&argc, &argv, MPI_THREAD_MULTIPLE, &thread_level);
  MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
  MPI_Comm_size(MPI_COMM_WORLD, &size_);
}

Session::~Session() {
  MPI_Finalize();
}

std::shared_ptr<RemoteEvaluators> remote_ranks(const Session& session) {
  if (session.size() < 2) return nullptr;
  return std::make_shared<Ranks>(session.size(), thread_level >= MPI_THREAD_MULTIPLE);
}

void serve(const Evaluator& evaluator) {
  for (;;) {
    MPI_Status status;
    const std::vector<char> b = receive(0, MPI_ANY_TAG, status);
    if (status.MPI_TAG == kTagStop) return;
    if (b.size() % sizeof(Design) != 0)
      throw std::runtime_error("a malformed batch of designs from MPI rank 0");
    std::vector<Design> designs(b.size() / sizeof(Design));
    if (!designs.empty()) std::memcpy(designs.data(), b.data(), b.size());
    Writer w;
    for (const Design& d : designs) put(w, evaluator.evaluate_safely(d));
    MPI_Send(w.bytes.data(), static_cast<int>(w.bytes.size()), MPI_BYTE, 0, kTagResult,
             MPI_COMM_WORLD);
  }
}

void abort_all(int code) {
  MPI_Abort(MPI_COMM_WORLD, code);
  std::_Exit(code);
}

}  // namespace cellvisor::design::mpi
