// Runs the SDO fuzz target over its seed corpus, then over inputs mutated from the seeds by a
// fixed-seed generator, so every build (gcc included) exercises the state machines.
#include <gtest/gtest.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>
#include <string>
#include <vector>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size);

namespace {
std::vector<std::string> seeds() {
  std::vector<std::string> out;
  for (const auto& e : std::filesystem::directory_iterator(CELLVISOR_FUZZ_CORPUS)) {
    std::ifstream in(e.path(), std::ios::binary);
    out.emplace_back(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  return out;
}
int run(const std::string& s) {
  return LLVMFuzzerTestOneInput(reinterpret_cast<const std::uint8_t*>(s.data()), s.size());
}
}  // namespace

TEST(CanopenSdoFuzz, SeedCorpusRunsClean) {
  const auto all = seeds();
  ASSERT_GE(all.size(), 6u) << "the seed corpus in " << CELLVISOR_FUZZ_CORPUS << " is missing";
  for (const auto& s : all) EXPECT_EQ(run(s), 0);
}

TEST(CanopenSdoFuzz, MutatedInputsRunClean) {
  const auto all = seeds();
  ASSERT_FALSE(all.empty());
  std::mt19937 rng(20261213);
  for (int i = 0; i < 20000; ++i) {
    std::string s = all[rng() % all.size()];
    const int edits = 1 + int(rng() % 6);
    for (int e = 0; e < edits; ++e) {
      switch (rng() % 4) {
        case 0:
          if (!s.empty()) s[rng() % s.size()] = char(rng());
          break;
        case 1:
          if (!s.empty()) s[rng() % s.size()] ^= char(1u << (rng() % 8));
          break;
        case 2: s.insert(s.begin() + std::ptrdiff_t(rng() % (s.size() + 1)), char(rng())); break;
        default:
          if (s.size() > 1) s.erase(rng() % s.size(), 1);
          break;
      }
    }
    ASSERT_EQ(run(s), 0);
  }
}
