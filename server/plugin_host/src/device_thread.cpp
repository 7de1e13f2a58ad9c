#include <dlfcn.h>
#include <pthread.h>

#include <cellvisor/server/device_thread.hpp>
#include <vector>

namespace cellvisor::server {

namespace {

std::int64_t steady_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

// What buried threads still use. Allocated once and never freed: the threads may run until the
// process ends.
struct Graveyard {
  std::mutex mutex;
  std::vector<std::unique_ptr<DeviceThread>> threads;
  std::vector<std::shared_ptr<void>> objects;
  std::vector<void*> libraries;
};
Graveyard& graveyard() {
  static auto* g = new Graveyard;
  return *g;
}

}  // namespace

DeviceThread::DeviceThread(const std::string& name) : work_(boost::asio::make_work_guard(io_)) {
  thread_ = std::thread([this] {
    io_.run();
    std::lock_guard lock(exit_mutex_);
    exited_ = true;
    exit_cv_.notify_all();
  });
  // The OS allows 15 characters; "dev:" keeps the device threads apart from the rest.
  const std::string os_name = ("dev:" + name).substr(0, 15);
  pthread_setname_np(thread_.native_handle(), os_name.c_str());
}

DeviceThread::~DeviceThread() {
  if (thread_.joinable()) {
    work_.reset();
    io_.stop();
    thread_.join();
  }
}

void DeviceThread::probe() {
  std::int64_t expected = 0;
  if (!probe_sent_.compare_exchange_strong(expected, steady_ns())) return;
  boost::asio::post(io_, [this] { probe_sent_.store(0); });
}

std::optional<DeviceThread::SteadyClock::duration> DeviceThread::probe_age() const {
  const std::int64_t sent = probe_sent_.load();
  if (sent == 0) return std::nullopt;
  return std::chrono::nanoseconds(steady_ns() - sent);
}

bool DeviceThread::stop(std::chrono::milliseconds grace) {
  if (!thread_.joinable()) return true;
  work_.reset();
  io_.stop();
  std::unique_lock lock(exit_mutex_);
  if (!exit_cv_.wait_for(lock, grace, [this] { return exited_; })) return false;
  lock.unlock();
  thread_.join();
  return true;
}

void DeviceThread::bury(std::unique_ptr<DeviceThread> t) {
  if (!t) return;
  t->work_.reset();
  t->io_.stop();  // should it ever return, the thread ends instead of running more of the device
  if (t->thread_.joinable()) t->thread_.detach();
  auto& g = graveyard();
  std::lock_guard lock(g.mutex);
  g.threads.push_back(std::move(t));
}

void keep_until_exit(std::shared_ptr<void> p) {
  auto& g = graveyard();
  std::lock_guard lock(g.mutex);
  g.objects.push_back(std::move(p));
}

void pin_library_of(const void* address) {
  Dl_info info{};
  if (!dladdr(address, &info) || !info.dli_fname) return;
  // RTLD_NOLOAD: only a new reference to the library already loaded, never a second copy.
  if (void* handle = dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD)) {
    auto& g = graveyard();
    std::lock_guard lock(g.mutex);
    g.libraries.push_back(handle);
  }
}

}  // namespace cellvisor::server
