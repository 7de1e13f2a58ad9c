// Fuzz target: the journal reader on a journal file from bytes (what a crash, a power cut, a
// full disk or a hostile copy could leave). Opening a file that is not a cellvisor journal of
// a known schema, or a damaged one, must be a JournalError naming the file; reading its runs,
// the events of each and the unfinished run (what a resume starts from) likewise. Anything
// else (another exception, a crash, a sanitizer report) is a finding.
#include <unistd.h>

#include <cellvisor/server/journal.hpp>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <system_error>

using cellvisor::server::Journal;
using cellvisor::server::JournalError;
using cellvisor::server::JournalQuery;

namespace {

// One folder per process, emptied after every input: the journal's -wal and -shm files too.
const std::filesystem::path& folder() {
  static const std::filesystem::path dir = [] {
    auto d = std::filesystem::temp_directory_path() /
             ("cellvisor-fuzz-journal-" + std::to_string(::getpid()));
    std::filesystem::create_directories(d);
    return d;
  }();
  return dir;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto file = folder() / "journal.db";
  {
    std::ofstream out(file, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  }
  try {
    const Journal j(file);
    for (const auto& run : j.runs()) {
      JournalQuery q;
      q.run = run.id;
      q.limit = 100;
      (void)j.query(q).events.size();
    }
    if (const auto unfinished = j.unfinished_run()) (void)unfinished->tail.size();
  } catch (const JournalError&) {
  }
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator(folder(), ec))
    std::filesystem::remove(entry.path(), ec);
  return 0;
}
