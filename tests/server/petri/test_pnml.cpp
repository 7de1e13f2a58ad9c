#include <gtest/gtest.h>

#include <cellvisor/petri/analysis.hpp>
#include <cellvisor/petri/pnml.hpp>
#include <string>

using namespace cellvisor::petri;

namespace {

const std::string kData = std::string(CELLVISOR_SOURCE_DIR) + "/tests/server/petri/data/";

void expect_same_arcs(const std::vector<Arc>& a, const std::vector<Arc>& b,
                      const std::string& what) {
  ASSERT_EQ(a.size(), b.size()) << what;
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].place, b[i].place) << what << " #" << i;
    EXPECT_EQ(a[i].weight, b[i].weight) << what << " #" << i;
  }
}

void expect_same_net(const Net& a, const Net& b) {
  ASSERT_EQ(a.place_count(), b.place_count());
  ASSERT_EQ(a.transition_count(), b.transition_count());
  for (PlaceId p = 0; p < a.place_count(); ++p) {
    EXPECT_EQ(a.place(p).name, b.place(p).name);
    EXPECT_EQ(a.place(p).initial, b.place(p).initial) << a.place(p).name;
    EXPECT_EQ(a.place(p).capacity, b.place(p).capacity) << a.place(p).name;
    EXPECT_EQ(a.place(p).resource, b.place(p).resource) << a.place(p).name;
  }
  for (TransitionId t = 0; t < a.transition_count(); ++t) {
    const Transition& x = a.transition(t);
    const Transition& y = b.transition(t);
    EXPECT_EQ(x.name, y.name);
    EXPECT_EQ(x.priority, y.priority) << x.name;
    EXPECT_EQ(x.task, y.task) << x.name;
    expect_same_arcs(x.in, y.in, x.name + " in");
    expect_same_arcs(x.out, y.out, x.name + " out");
    expect_same_arcs(x.inhibit, y.inhibit, x.name + " inhibit");
    expect_same_arcs(x.fail_out, y.fail_out, x.name + " fail_out");
    ASSERT_EQ(x.fail_routes.size(), y.fail_routes.size()) << x.name;
    for (std::size_t r = 0; r < x.fail_routes.size(); ++r) {
      EXPECT_EQ(x.fail_routes[r].code, y.fail_routes[r].code) << x.name;
      expect_same_arcs(x.fail_routes[r].out, y.fail_routes[r].out,
                       x.name + " " + x.fail_routes[r].code);
    }
  }
}

std::string error_of(const std::string& xml) {
  try {
    read_pnml(xml);
  } catch (const PnmlError& e) {
    return e.what();
  }
  return "<no PnmlError>";
}

std::string ptnet(const std::string& page_body) {
  return R"(<?xml version="1.0"?><pnml xmlns="http://www.pnml.org/version-2009/grammar/pnml">)"
         R"(<net id="n" type="http://www.pnml.org/version-2009/grammar/ptnet"><page id="pg">)" +
         page_body + "</page></net></pnml>";
}

}  // namespace

TEST(Pnml, RoundTripKeepsEveryFeature) {
  Net net;
  Place raw;
  raw.name = "raw parts";  // not a valid XML id: the writer must invent one
  raw.initial = 4;
  net.add_place(raw);
  Place robot;
  robot.name = "robotA.idle";
  robot.initial = 1;
  robot.resource = true;
  net.add_place(robot);
  Place tray;
  tray.name = "tray<&>\"";
  tray.capacity = 3;
  net.add_place(tray);
  Place scrap;
  scrap.name = "1scrap";
  net.add_place(scrap);
  Transition pick;
  pick.name = "pick";
  pick.in = {{0, 2}, {1, 1}};
  pick.out = {{2, 2}};
  pick.inhibit = {{2, 3}};
  pick.fail_out = {{3, 1}, {1, 1}};
  pick.fail_routes = {{"timeout", {{0, 2}, {1, 1}}}, {"following_error", {{3, 1}}}};
  pick.task = true;
  pick.priority = -4;
  net.add_transition(pick);
  Transition back;
  back.name = "robotA.idle";  // a transition may share a place's name
  back.in = {{2, 1}};
  back.out = {{1, 1}, {2, 1}};
  back.priority = 7;
  net.add_transition(back);

  PnmlOptions opt;
  opt.net_id = "cell";
  opt.name = "round trip";
  opt.place_positions["raw parts"] = {12.5, -3};
  opt.transition_positions["pick"] = {40, 8};
  const std::string xml = write_pnml(net, opt);
  EXPECT_NE(xml.find(R"(type="http://www.pnml.org/version-2009/grammar/ptnet")"),
            std::string::npos);
  EXPECT_NE(xml.find(R"(<position x="12.5" y="-3" />)"), std::string::npos) << xml;
  EXPECT_NE(xml.find("<text>round trip</text>"), std::string::npos);
  const Net back_in = read_pnml(xml);
  expect_same_net(net, back_in);
  // And once more: what was read writes the same document.
  EXPECT_EQ(write_pnml(back_in, opt), xml);
}

TEST(Pnml, ReadsAHandWrittenFileWithPagesReferencesAndInhibitors) {
  const Net net = read_pnml_file(kData + "workcell.pnml");
  ASSERT_EQ(net.place_count(), 5u);
  ASSERT_EQ(net.transition_count(), 4u);
  EXPECT_EQ(net.place(0).name, "input");
  EXPECT_EQ(net.place(0).initial, 2u);
  EXPECT_EQ(net.place(1).name, "robot.idle");
  EXPECT_EQ(net.place(1).initial, 1u);
  EXPECT_TRUE(net.place(1).resource);
  EXPECT_EQ(net.place(4).name, "drilled");  // from the nested page
  const Transition& arrive = net.transition(*net.find_transition("arrive"));
  ASSERT_EQ(arrive.inhibit.size(), 1u);
  EXPECT_EQ(arrive.inhibit[0].place, 0u);
  EXPECT_EQ(arrive.inhibit[0].weight, 3u);
  EXPECT_TRUE(arrive.in.empty());
  const Transition& drill = net.transition(*net.find_transition("drill"));
  EXPECT_TRUE(drill.task);
  EXPECT_EQ(drill.priority, 2);
  ASSERT_EQ(drill.out.size(), 2u);
  EXPECT_EQ(drill.out[1].place, *net.find_place("robot.idle"));  // through the reference place
  const Transition& unload = net.transition(*net.find_transition("unload"));
  EXPECT_EQ(unload.in[0].weight, 2u);

  // The imported net analyses like any other: parts pile up at the output, the inhibitor
  // keeps the input at three, and the robot is safe by its P-invariant.
  AnalysisOptions o;
  o.max_states = 2000;
  const AnalysisReport r = analyze(net, o);
  EXPECT_EQ(r.bounded.verdict, Verdict::violated);
  EXPECT_TRUE(r.bounds[*net.find_place("output")].unbounded);
  EXPECT_EQ(r.bounds[*net.find_place("input")].bound, Tokens{3});
  EXPECT_EQ(r.resources_safe.verdict, Verdict::holds);
}

TEST(Pnml, RefusesAColouredNetNamingItsType) {
  try {
    read_pnml_file(kData + "coloured.pnml");
    FAIL() << "a coloured net was imported";
  } catch (const PnmlError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("coloured.pnml: pnml: net \"colours\" has type "
                       "\"http://www.pnml.org/version-2009/grammar/symmetricnet\" (a symmetric "
                       "(coloured) net); only Place/Transition nets"),
              std::string::npos)
        << msg;
  }
}

TEST(Pnml, RefusesWhatAPlaceTransitionNetCannotSay) {
  EXPECT_EQ(error_of(ptnet(
                R"(<place id="p"><hlinitialMarking><text>x</text></hlinitialMarking></place>)")),
            "pnml: place id \"p\": <hlinitialMarking> is a high-level net construct that a "
            "Place/Transition net cannot represent");
  EXPECT_EQ(error_of(ptnet(R"(<place id="p"/><transition id="t"/>)"
                           R"(<arc id="a" source="p" target="t"><type value="reset"/></arc>)")),
            "pnml: arc id \"a\" has arc type \"reset\", which a Place/Transition net cannot "
            "represent (supported: normal, inhibitor, read)");
  EXPECT_EQ(
      error_of(ptnet(R"(<transition id="t"><condition><text>x>1</text></condition></transition>)")),
      "pnml: transition id \"t\": <condition> is a high-level net construct that a "
      "Place/Transition net cannot represent");
  EXPECT_EQ(
      error_of(ptnet(R"(<place id="p"><initialMarking><text>two</text></initialMarking></place>)")),
      "pnml: place id \"p\": initialMarking \"two\" is not a non-negative integer (a P/T "
      "net counts plain tokens)");
  EXPECT_EQ(
      error_of(ptnet(
          R"(<place id="p"/><transition id="t"/>)"
          R"(<arc id="a" source="p" target="t"><inscription><text>0</text></inscription></arc>)")),
      "pnml: arc id \"a\": inscription \"0\" is not a positive integer (a P/T net counts "
      "plain tokens)");
  EXPECT_EQ(error_of(ptnet(R"(<place id="p"/><place id="q"/><arc id="a" source="p" target="q"/>)")),
            "pnml: arc id \"a\" joins two places; arcs run between a place and a transition");
  EXPECT_EQ(
      error_of(ptnet(R"(<place id="p"/><transition id="t"/><arc id="a" source="p" target="x"/>)")),
      "pnml: arc id \"a\": target \"x\" is no place or transition");
  EXPECT_EQ(error_of(ptnet(R"(<place id="p"/><transition id="p"/>)")),
            "pnml: id \"p\" is used twice (ids must be unique in a document)");
  EXPECT_EQ(
      error_of(ptnet(
          R"(<place id="p"><name><text>x</text></name></place><place id="q"><name><text>x</text></name></place>)")),
      "pnml: place id \"q\": name \"x\" is already used by another place (cellvisor "
      "identifies nodes by name)");
  EXPECT_EQ(error_of(ptnet(R"(<referencePlace id="r1" ref="r2"/><referencePlace id="r2" ref="r1"/>)"
                           R"(<transition id="t"/><arc id="a" source="r1" target="t"/>)")),
            "pnml: arc id \"a\": the reference nodes from \"r1\" form a cycle");
  EXPECT_EQ(
      error_of("<pnml><net id=\"a\" type=\"http://www.pnml.org/version-2009/grammar/ptnet\"/>"
               "<net id=\"b\" type=\"http://www.pnml.org/version-2009/grammar/ptnet\"/></pnml>"),
      "pnml: the document holds 2 nets; exactly one is expected");
  EXPECT_EQ(error_of("<pnml><net id=\"a\"/></pnml>"),
            "pnml: net \"a\" has no type attribute; expected "
            "\"http://www.pnml.org/version-2009/grammar/ptnet\"");
  EXPECT_EQ(error_of("<pnml>\n<net id=\"a\">\n<page id=\"x\"></net></pnml>"),
            "pnml: line 3: malformed XML: Start-end tags mismatch");
  EXPECT_THROW(read_pnml_file(kData + "does-not-exist.pnml"), PnmlError);
}

TEST(Pnml, ReadArcsAndParallelArcsAreFaithful) {
  const Net net = read_pnml(ptnet(
      R"(<place id="p"><initialMarking><text>1</text></initialMarking></place><place id="q"/>)"
      R"(<transition id="t"/>)"
      R"(<arc id="a1" source="p" target="t"><toolspecific tool="other"><arctype>read</arctype></toolspecific></arc>)"
      R"(<arc id="a2" source="t" target="q"/><arc id="a3" source="t" target="q"/>)"
      R"(<arc id="a4" source="q" target="t"><arctype><text>inhibitor</text></arctype></arc>)"));
  const Transition& t = net.transition(0);
  ASSERT_EQ(t.in.size(), 1u);
  EXPECT_EQ(t.in[0].place, 0u);
  ASSERT_EQ(t.out.size(), 2u);
  EXPECT_EQ(t.out[0].place, 0u);  // the read arc gives the token back
  EXPECT_EQ(t.out[1].place, 1u);
  EXPECT_EQ(t.out[1].weight, 2u);  // two parallel arcs add up
  ASSERT_EQ(t.inhibit.size(), 1u);
  EXPECT_EQ(t.inhibit[0].place, 1u);
}

TEST(Pnml, NetIdIsMadeAValidXmlId) {
  Net net;
  Place p;
  p.name = "a";
  net.add_place(p);
  PnmlOptions o;
  o.net_id = "2 robots/cell";
  const std::string xml = write_pnml(net, o);
  EXPECT_NE(xml.find(R"(<net id="_2_robots_cell")"), std::string::npos) << xml;
  EXPECT_EQ(read_pnml(xml).place(0).name, "a");
  o.net_id = "light-machining";
  EXPECT_NE(write_pnml(net, o).find(R"(<net id="light-machining")"), std::string::npos);
}

TEST(Pnml, TapaalsInhibitorAttributeMakesAnInhibitorArc) {
  // TAPAAL writes the arc's kind as an attribute. Read as a normal arc, "grow" would need two
  // tokens in p and the net would be dead at once.
  const Net net = read_pnml(ptnet(
      R"(<place id="p"/><transition id="grow"/><transition id="shrink"/>)"
      R"(<arc id="a1" source="p" target="grow" type="inhibitor"><inscription><text>2</text></inscription></arc>)"
      R"(<arc id="a2" source="grow" target="p" type="normal"/>)"
      R"(<arc id="a3" source="p" target="shrink"/>)"));
  const Transition& grow = net.transition(*net.find_transition("grow"));
  EXPECT_TRUE(grow.in.empty());
  ASSERT_EQ(grow.inhibit.size(), 1u);
  EXPECT_EQ(grow.inhibit[0].weight, 2u);
  const AnalysisReport r = analyze(net);
  EXPECT_EQ(r.state_space.states, 3u);  // p holds 0, 1 or 2
  EXPECT_TRUE(r.state_space.complete);
  EXPECT_EQ(r.deadlock_free.verdict, Verdict::holds);
  EXPECT_EQ(r.bounds[0].bound, Tokens{2});
}

TEST(Pnml, ArcKindsThatAreUnknownOrDisagreeAreRefused) {
  EXPECT_EQ(error_of(ptnet(R"(<place id="p"/><transition id="t"/>)"
                           R"(<arc id="a" source="p" target="t" type="transport"/>)")),
            "pnml: arc id \"a\" has arc type \"transport\", which a Place/Transition net cannot "
            "represent (supported: normal, inhibitor, read)");
  EXPECT_EQ(
      error_of(ptnet(
          R"(<place id="p"/><transition id="t"/>)"
          R"(<arc id="a" source="p" target="t" type="normal"><type value="inhibitor"/></arc>)")),
      "pnml: arc id \"a\": its <type> says \"inhibitor\" but its attribute type says "
      "otherwise");
  EXPECT_EQ(
      error_of(ptnet(
          R"(<place id="p"/><transition id="t"/>)"
          R"(<arc id="a" source="p" target="t" weight="2"><inscription><text>3</text></inscription></arc>)")),
      "pnml: arc id \"a\": the weight attribute says 2 but the inscription says 3");
  const Net net = read_pnml(ptnet(R"(<place id="p"/><transition id="t"/>)"
                                  R"(<arc id="a" source="p" target="t" weight="4"/>)"));
  EXPECT_EQ(net.transition(0).in.at(0).weight, 4u);
}

TEST(Pnml, NumbersBeyond32BitsAreOutOfRange) {
  EXPECT_EQ(
      error_of(ptnet(
          R"(<place id="p"><initialMarking><text>4294967296</text></initialMarking></place>)")),
      "pnml: place id \"p\": initialMarking \"4294967296\" is out of range (at most "
      "4294967295)");
  EXPECT_EQ(
      error_of(ptnet(
          R"(<place id="p"><initialMarking><text>123456789012345678901234567890</text></initialMarking></place>)")),
      "pnml: place id \"p\": initialMarking \"123456789012345678901234567890\" is out of "
      "range (at most 4294967295)");
  EXPECT_EQ(
      error_of(ptnet(
          R"(<place id="p"/><transition id="t"/>)"
          R"(<arc id="a" source="p" target="t"><inscription><text>18446744073709551616</text></inscription></arc>)")),
      "pnml: arc id \"a\": inscription \"18446744073709551616\" is out of range (at most "
      "4294967295)");
  EXPECT_EQ(
      error_of(ptnet(R"(<place id="p"><initialMarking><text>-1</text></initialMarking></place>)")),
      "pnml: place id \"p\": initialMarking \"-1\" is not a non-negative integer (a P/T "
      "net counts plain tokens)");
  // The largest count is a count like any other.
  const Net net = read_pnml(
      ptnet(R"(<place id="p"><initialMarking><text>4294967295</text></initialMarking></place>)"));
  EXPECT_EQ(net.place(0).initial, 4294967295u);
}

TEST(Pnml, ParallelArcWeightsAddInCheckedArithmetic) {
  const std::string nodes = R"(<place id="p"/><transition id="t"/>)";
  auto arc = [](const std::string& id, const std::string& w) {
    return R"(<arc id=")" + id + R"(" source="p" target="t"><inscription><text>)" + w +
           "</text></inscription></arc>";
  };
  EXPECT_EQ(error_of(ptnet(nodes + arc("a", "2147483648") + arc("b", "2147483648"))),
            "pnml: arc id \"b\": the parallel input arcs between \"p\" and \"t\" add up to "
            "4294967296, out of range (at most 4294967295)");
  EXPECT_EQ(
      error_of(ptnet(nodes + arc("a", "2147483648") + arc("b", "2147483647") + arc("c", "1"))),
      "pnml: arc id \"c\": the parallel input arcs between \"p\" and \"t\" add up to "
      "4294967296, out of range (at most 4294967295)");
  const Net net = read_pnml(ptnet(nodes + arc("a", "2147483648") + arc("b", "2147483647")));
  EXPECT_EQ(net.transition(0).in.at(0).weight, 4294967295u);
}

TEST(Pnml, DeeplyNestedPagesAreRefusedWithAnError) {
  auto nested = [](int depth) {
    std::string open;
    std::string close;
    for (int i = 0; i < depth; ++i) {
      open += "<page id=\"pg" + std::to_string(i) + "\">";
      close += "</page>";
    }
    return R"(<?xml version="1.0"?><pnml><net id="n" type="http://www.pnml.org/version-2009/grammar/ptnet">)" +
           open + R"(<place id="deep"/>)" + close + "</net></pnml>";
  };
  EXPECT_EQ(error_of(nested(20000)),
            "pnml: page id \"pg64\" is nested 65 pages deep; at most 64 levels are read");
  EXPECT_EQ(read_pnml(nested(64)).place(0).name, "deep");
}
