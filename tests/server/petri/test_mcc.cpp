// The contest's own models and property files: every answer must agree with the contest's
// published one (tests/server/petri/mcc/<model>/<model>-<category>.out).
#include <gtest/gtest.h>

#include <cellvisor/petri/mcc.hpp>
#include <cellvisor/petri/pnml.hpp>
#include <fstream>
#include <map>
#include <sstream>

using namespace cellvisor::petri;

namespace {

const std::string kMcc = std::string(CELLVISOR_SOURCE_DIR) + "/tests/server/petri/mcc/";

// id -> value ("TRUE", "FALSE" or a bound) from "FORMULA <id> <value> TECHNIQUES ..." lines.
std::map<std::string, std::string> answers(const std::vector<std::string>& lines) {
  std::map<std::string, std::string> out;
  for (const std::string& l : lines) {
    std::istringstream in(l);
    std::string word, id, value;
    if (in >> word >> id >> value && word == "FORMULA") out[id] = value;
  }
  return out;
}

std::vector<std::string> lines_of(const std::string& path) {
  std::ifstream in(path);
  std::vector<std::string> out;
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}

struct Case {
  std::string model;
  std::string category;  // the XML file's name
  std::string suffix;    // the answer file's
};

class Mcc : public ::testing::TestWithParam<Case> {};

TEST_P(Mcc, EveryAnswerAgreesWithTheContest) {
  const Case& c = GetParam();
  const std::string dir = kMcc + c.model + "/";
  const Net net = read_pnml_file(dir + "model.pnml");
  const auto props = read_mcc_properties_file(net, dir + c.category + ".xml");
  ASSERT_EQ(props.size(), 16u);
  const auto expected = answers(lines_of(dir + c.model + "-" + c.suffix + ".out"));
  ASSERT_EQ(expected.size(), 16u);
  const auto got_lines = mcc_answers(net, props);
  const auto got = answers(got_lines);
  ASSERT_EQ(got.size(), 16u);
  for (const auto& [id, value] : expected) {
    ASSERT_TRUE(got.count(id)) << id;
    EXPECT_EQ(got.at(id), value) << id;
  }
  for (const std::string& l : got_lines)
    EXPECT_NE(l.find(" TECHNIQUES EXPLICIT"), std::string::npos) << l;
}

std::vector<Case> cases() {
  std::vector<Case> out;
  for (const char* m : {"FMS-PT-00002", "Philosophers-PT-000005"}) {
    for (const auto& [cat, suf] :
         std::vector<std::pair<const char*, const char*>>{{"ReachabilityCardinality", "RC"},
                                                          {"ReachabilityFireability", "RF"},
                                                          {"CTLCardinality", "CTLC"},
                                                          {"CTLFireability", "CTLF"},
                                                          {"UpperBounds", "UB"}})
      out.push_back({m, cat, suf});
  }
  return out;
}

INSTANTIATE_TEST_SUITE_P(Contest, Mcc, ::testing::ValuesIn(cases()), [](const auto& param_info) {
  std::string n = param_info.param.model + "_" + param_info.param.category;
  for (char& ch : n) {
    if (!std::isalnum(static_cast<unsigned char>(ch))) ch = '_';
  }
  return n;
});

TEST(MccRead, AnUnknownPlaceIsNamedWithThePropertyId) {
  const Net net = read_pnml_file(kMcc + "FMS-PT-00002/model.pnml");
  const std::string xml = R"(<?xml version="1.0"?>
<property-set xmlns="http://mcc.lip6.fr/"><property><id>X-00</id><formula>
<exists-path><finally><integer-le><integer-constant>1</integer-constant>
<tokens-count><place>nowhere</place></tokens-count></integer-le></finally></exists-path>
</formula></property></property-set>)";
  try {
    read_mcc_properties(net, xml);
    FAIL() << "accepted an unknown place";
  } catch (const PropertyError& e) {
    EXPECT_EQ(e.pointer(), "X-00");
    EXPECT_NE(std::string(e.what()).find("no place \"nowhere\""), std::string::npos) << e.what();
  }
}

TEST(MccRead, LtlIsRefusedInWords) {
  const Net net = read_pnml_file(kMcc + "FMS-PT-00002/model.pnml");
  const std::string xml = R"(<property-set xmlns="http://mcc.lip6.fr/"><property><id>L-00</id>
<formula><all-paths><globally><finally><is-fireable><transition>tx</transition></is-fireable>
</finally></globally></all-paths></formula></property></property-set>)";
  EXPECT_THROW(
      {
        try {
          read_mcc_properties(net, xml);
        } catch (const PropertyError& e) {
          EXPECT_NE(std::string(e.what()).find("not a state formula"), std::string::npos)
              << e.what();
          throw;
        }
      },
      PropertyError);
}

TEST(MccRead, MalformedXmlIsRefused) {
  const Net net = read_pnml_file(kMcc + "FMS-PT-00002/model.pnml");
  EXPECT_THROW(read_mcc_properties(net, "<property-set><property>"), PropertyError);
}

}  // namespace
