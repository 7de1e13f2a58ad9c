// Replays every example exchange of docs/api.md against the real daemon. An example is a
// fenced block of lines "--> request" and "<-- reply"; a reply matches when every member it
// shows has the value shown (members it leaves out may have any value). A line
// "# cellvisord OPTIONS" in the block adds options to the daemon's command line, the word FILE
// standing for a new file.
#include <gtest/gtest.h>

#include "api_harness.hpp"

using namespace apitest;

namespace {

struct Example {
  int line;
  std::vector<std::pair<bool, std::string>> messages;  // true: sent
  std::vector<std::string> options;                     // from a "# cellvisord" line
};

std::vector<Example> examples() {
  std::ifstream in(fs::path(CELLVISOR_SOURCE_DIR) / "docs/api.md");
  std::vector<Example> out;
  std::string l;
  int n = 0;
  bool in_block = false;
  while (std::getline(in, l)) {
    ++n;
    if (l.starts_with("```")) {
      in_block = !in_block;
      if (in_block) out.push_back({n, {}, {}});
      else if (out.back().messages.empty()) out.pop_back();
      continue;
    }
    if (!in_block) continue;
    if (l.starts_with("# cellvisord ")) {
      std::istringstream words(l.substr(13));
      for (std::string w; words >> w;) out.back().options.push_back(w);
    }
    if (l.starts_with("--> ")) out.back().messages.emplace_back(true, l.substr(4));
    else if (l.starts_with("<-- ")) out.back().messages.emplace_back(false, l.substr(4));
  }
  return out;
}

// Every member of `expected` appears in `actual` with the same value; arrays match element-wise
// and have the same length.
bool contains(const json& actual, const json& expected, std::string& where) {
  if (expected.is_object()) {
    if (!actual.is_object()) return false;
    for (const auto& [k, v] : expected.items()) {
      if (!actual.contains(k)) {
        where += "/" + k + " (missing)";
        return false;
      }
      std::string sub = where + "/" + k;
      if (!contains(actual[k], v, sub)) {
        where = sub;
        return false;
      }
    }
    return true;
  }
  if (expected.is_array()) {
    if (!actual.is_array() || actual.size() != expected.size()) return false;
    for (std::size_t i = 0; i < expected.size(); ++i) {
      std::string sub = where + "/" + std::to_string(i);
      if (!contains(actual[i], expected[i], sub)) {
        where = sub;
        return false;
      }
    }
    return true;
  }
  return actual == expected;
}

}  // namespace

TEST(ApiDocs, EveryExampleExchangeReplays) {
  auto all = examples();
  ASSERT_GE(all.size(), 10u) << "docs/api.md should hold an example for every method";
  for (const auto& ex : all) {
    SCOPED_TRACE("docs/api.md:" + std::to_string(ex.line));
    // Each example runs on its own fresh daemon in virtual time, cell untouched.
    std::vector<std::string> options = {"--virtual-time"};
    const fs::path files = fs::temp_directory_path() / ("cellvisor-docs-" + std::to_string(::getpid()) + "-" +
                                                        std::to_string(ex.line));
    struct RemovedAfterwards {
      fs::path dir;
      ~RemovedAfterwards() {
        std::error_code ec;
        fs::remove_all(dir, ec);
      }
    } cleanup{files};  // declared before the daemon: removed once it has stopped
    for (auto o : ex.options) {
      if (o == "FILE") {
        fs::remove_all(files);
        fs::create_directories(files);
        o = (files / "file").string();
      }
      options.push_back(o);
    }
    Daemon d(options);
    RawConnection c(d.port());
    for (const auto& [sent, text] : ex.messages) {
      if (sent) {
        ASSERT_TRUE(c.send(text + "\n"));
        continue;
      }
      auto got = c.line();
      ASSERT_TRUE(got) << "no reply for the line expecting " << text;
      json actual = json::parse(*got);
      json expected = json::parse(text);
      std::string where;
      EXPECT_TRUE(contains(actual, expected, where)) << "at " << where << "\nexpected " << text << "\n     got " << *got;
    }
  }
}
