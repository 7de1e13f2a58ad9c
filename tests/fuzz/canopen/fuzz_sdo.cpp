// Fuzz target of the SDO state machines. The first byte picks a side: the server over a small
// object dictionary (every further 8 bytes are a client request) or the client in an upload
// or a download (every further 8 bytes are a server response). Invariants are checked with
// __builtin_trap so libFuzzer and the replay test both catch a broken one.
#include <cellvisor/canopen/object_dictionary.hpp>
#include <cellvisor/canopen/protocol.hpp>

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

using namespace cellvisor::canopen;

namespace {

void check(bool ok) {
  if (!ok) __builtin_trap();
}

void fuzz_server(std::span<const std::uint8_t> in) {
  ObjectDictionary od;
  od.add(0x1000, 0, "device type", DataType::u32, Access::ro, 0x00020192);
  od.add(0x1017, 0, "heartbeat", DataType::u16, Access::rw, 0).max = 60000;
  od.add(0x6060, 0, "mode", DataType::i8, Access::rw, 0).min = -1;
  od.add(0x2000, 1, "write only", DataType::u32, Access::wo, 0);
  od.add_string(0x1008, 0, "name", Access::const_, "cellvisor drive-sim");
  od.add_string(0x2001, 0, "label", Access::rw, "");
  SdoServer server(od);
  while (in.size() >= 8) {
    const auto request = in.first(8);
    in = in.subspan(8);
    const auto response = server.handle(request);
    if ((request[0] >> 5) == 4) check(!response && !server.busy());  // a client abort ends it silently
    else check(response.has_value());
    if (response && (*response)[0] == 0x80) check(!server.busy());
    check(od.find(0x1017, 0)->raw() <= 60000);
    check(od.find(0x1008, 0)->value.size() == 19);
    check(od.find(0x2001, 0)->value.size() <= 4096);
  }
  // A request shorter than a frame is answered with an abort.
  if (!in.empty()) {
    const auto response = server.handle(in);
    check(response && (*response)[0] == 0x80);
  }
}

void fuzz_client(bool upload, std::span<const std::uint8_t> in) {
  std::vector<std::uint8_t> data;
  if (!upload && !in.empty()) {
    const std::size_t n = std::min<std::size_t>(in[0], in.size() - 1);
    data.assign(in.begin() + 1, in.begin() + 1 + std::ptrdiff_t(n));
    in = in.subspan(1 + n);
  }
  auto t = upload ? SdoClientTransfer::upload(0x1008, 0) : SdoClientTransfer::download(0x2001, 0, data);
  const auto first = t.start();
  check(upload ? first[0] == 0x40 : (first[0] & 0xE0) == 0x20);
  bool ended = false;
  while (in.size() >= 8) {
    const auto a = t.on_response(in.first(8));
    in = in.subspan(8);
    if (ended) check(a.step == SdoClientTransfer::Step::failed);  // nothing is accepted after the end
    if (a.step == SdoClientTransfer::Step::failed) {
      check(!a.reason.empty());  // a server may send an abort with code 0; it is reported as it came
      if (a.send_abort) check(a.abort != 0);
      if (a.send_abort) check(a.frame[0] == 0x80);
      ended = true;
    }
    if (a.step == SdoClientTransfer::Step::done) ended = true;
    if (a.step == SdoClientTransfer::Step::send) check(!ended);
    check(t.data().size() <= (1u << 20) + 7);
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const std::span<const std::uint8_t> in(data + 1, size - 1);
  switch (data[0] % 3) {
    case 0: fuzz_server(in); break;
    case 1: fuzz_client(true, in); break;
    default: fuzz_client(false, in); break;
  }
  return 0;
}
