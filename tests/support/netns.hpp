// Two network namespaces joined by a veth pair, addresses only inside them (10.211.0.1 and .2)
// and a multicast route over the veth for DDS discovery: what two machines on one LAN segment
// are to each other. Made with ip(8), which needs root; `why` says what failed when they could
// not be made. Removed, with the veth, at destruction.
#pragma once

#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "support/run.hpp"

namespace cellvisor::test {

struct NamespacePair {
  std::string a, b, veth_a, veth_b, why;
  bool ok = false;
  // `prefix`: a few letters naming the test; the process id makes the names unique.
  explicit NamespacePair(const std::string& prefix) {
    const std::string id = std::to_string(::getpid() % 100000);
    a = prefix + id + "a", b = prefix + id + "b", veth_a = "cva" + id, veth_b = "cvb" + id;
    const std::vector<std::string> steps = {
        "ip netns add " + a, "ip netns add " + b,
        "ip link add " + veth_a + " netns " + a + " type veth peer name " + veth_b + " netns " + b,
        "ip -n " + a + " addr add 10.211.0.1/24 dev " + veth_a,
        "ip -n " + b + " addr add 10.211.0.2/24 dev " + veth_b,
        "ip -n " + a + " link set lo up", "ip -n " + b + " link set lo up",
        "ip -n " + a + " link set " + veth_a + " up", "ip -n " + b + " link set " + veth_b + " up",
        "ip -n " + a + " route add 224.0.0.0/4 dev " + veth_a,
        "ip -n " + b + " route add 224.0.0.0/4 dev " + veth_b};
    for (const auto& step : steps)
      if (std::system((step + " 2>/dev/null").c_str()) != 0) {
        why = "\"" + step + "\" failed";
        return;
      }
    ok = true;
  }
  ~NamespacePair() {
    [[maybe_unused]] int rc = std::system(("ip netns del " + a + " 2>/dev/null").c_str());
    rc = std::system(("ip netns del " + b + " 2>/dev/null").c_str());
  }
  NamespacePair(const NamespacePair&) = delete;
  NamespacePair& operator=(const NamespacePair&) = delete;

  // Packets that crossed the veth into namespace b so far.
  long received_by_b() const {
    const std::string scratch = "/tmp/" + b + "-rx";
    const auto r = run("ip netns exec " + b + " cat /sys/class/net/" + veth_b +
                           "/statistics/rx_packets",
                       scratch);
    std::remove((scratch + ".out").c_str());
    std::remove((scratch + ".err").c_str());
    return r.exit_code == 0 ? std::stol(r.out) : -1;
  }
};

}  // namespace cellvisor::test
