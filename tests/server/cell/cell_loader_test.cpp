// The cell loader: one test per class of error, each checking the located message, plus what a
// valid cell compiles to.
#include <gtest/gtest.h>

#include <cellvisor/petri/pnml.hpp>
#include <cellvisor/server/cell.hpp>
#include <cellvisor/server/json_schema.hpp>
#include <fstream>
#include <map>

using namespace cellvisor;
using namespace cellvisor::server;

namespace {

std::vector<Diagnostic> errors_of(const std::string& text, const ParameterOverrides& p = {}) {
  try {
    parse_cell(text, "cells/test.json", p);
  } catch (const CellError& e) {
    return e.diagnostics();
  }
  return {};
}

std::vector<Diagnostic> errors_of_file(const std::string& text, const std::string& file) {
  try {
    parse_cell(text, file);
  } catch (const CellError& e) {
    return e.diagnostics();
  }
  return {};
}

// A small valid cell with a hole where a test puts its own transitions.
std::string cell_with(const std::string& transitions, const std::string& extra = "") {
  return R"({"cell": "t", "devices": {"robotA": {"type": "sim_device"}}, )" + extra + R"(
    "net": {"places": {"a": {"tokens": 1}, "b": {}}, "transitions": )" + transitions + "}}";
}

::testing::AssertionResult has(const std::vector<Diagnostic>& ds, const std::string& pointer, const std::string& words) {
  for (const auto& d : ds)
    if (d.pointer == pointer && d.message.find(words) != std::string::npos) return ::testing::AssertionSuccess();
  auto r = ::testing::AssertionFailure() << "no diagnostic at " << pointer << " containing \"" << words << "\"; got:";
  for (const auto& d : ds) r << "\n  " << d.to_string();
  return r;
}

}  // namespace

TEST(CellLoader, CompilesAValidCellInDeclarationOrder) {
  const Cell c = parse_cell(cell_with(R"({"z_first": {"in": {"a": 1}, "out": {"b": 1}, "do": {"device": "robotA", "instruction": "go"}, "timeout_s": 2},
                                           "a_second": {"in": {"b": 1}, "out": {"a": 1}, "priority": 3}})"),
                            "/srv/cells/t.json");
  ASSERT_EQ(c.net.transition_count(), 2u);
  EXPECT_EQ(c.net.transition(0).name, "z_first");  // file order, not alphabetical
  EXPECT_EQ(c.net.transition(1).name, "a_second");
  EXPECT_TRUE(c.net.transition(0).task);
  EXPECT_FALSE(c.net.transition(1).task);
  EXPECT_EQ(c.net.transition(1).priority, 3);
  ASSERT_TRUE(c.transitions[0].step);
  EXPECT_EQ(c.transitions[0].step->device, "robotA");
  EXPECT_DOUBLE_EQ(*c.transitions[0].step->timeout_s, 2.0);
  EXPECT_EQ(c.directory(), "/srv/cells");
  EXPECT_EQ(c.net.place(0).initial, 1u);
}

TEST(CellLoader, ReportsInvalidJsonWithLineAndColumn) {
  auto ds = errors_of("{\n  \"cell\": \"x\",\n  oops\n}");
  ASSERT_EQ(ds.size(), 1u);
  EXPECT_EQ(ds[0].file, "cells/test.json");
  EXPECT_NE(ds[0].message.find("line 3, column"), std::string::npos) << ds[0].message;
}

// Found by cell_fuzz_load (tests/fuzz/corpus/cell_load/number_overflow): the JSON library's
// number overflow is not a parse error and escaped the loader.
TEST(CellLoader, ANumberOutOfRangeIsAnErrorNotAnException) {
  auto ds = errors_of(
      R"({"cell": "t", "devices": {"d": {"type": "sim_device"}}, "net": {"places": {"a": {"tokens": 1e400}}}})");
  ASSERT_EQ(ds.size(), 1u);
  EXPECT_TRUE(has(ds, "", "not valid JSON"));
  EXPECT_TRUE(has(ds, "", "number overflow"));
}

// The corpus of cell_fuzz_load holds a document of deeply nested arrays: the loader's walks over
// a parsed document recurse, and under AddressSanitizer's larger frames it overflowed the stack.
TEST(CellLoader, ADocumentNestedDeeperThanTheLimitIsRefusedBeforeItIsParsed) {
  const std::string deep = R"({"cell": "t", "parameters": {"p": )" + std::string(100000, '[') +
                           std::string(100000, ']') + "}}";
  auto ds = errors_of(deep);
  ASSERT_EQ(ds.size(), 1u);
  EXPECT_TRUE(has(ds, "", "nests arrays and objects deeper than 64 levels"));
  // 64 levels are still a document like any other: the loader goes on to its checks.
  const std::string ok = R"({"cell": "t", "x": )" + std::string(62, '[') + std::string(62, ']') + "}";
  EXPECT_FALSE(has(errors_of(ok), "", "deeper than"));
}

TEST(CellLoader, ReportsAMissingFile) {
  try {
    load_cell("/nonexistent/cell.json");
    FAIL();
  } catch (const CellError& e) {
    EXPECT_EQ(e.diagnostics().at(0).to_string(), "/nonexistent/cell.json: /: cannot read the cell file: no such file");
  }
}

TEST(CellLoader, SchemaViolationsAreLocated) {
  auto ds = errors_of(R"({"cell": "t", "devices": {"d": {"type": "x"}}, "net": {"places": {"a": {"tokens": -1}}, "transitions": {"t": {"in": {"a": 0}}}}, "colour": 1})");
  EXPECT_TRUE(has(ds, "/net/places/a/tokens", "")) ;
  EXPECT_TRUE(has(ds, "/net/transitions/t/in/a", ""));
  EXPECT_TRUE(has(ds, "/colour", "unknown member \"colour\"; allowed here: \"$schema\", \"cell\""));
}

TEST(CellLoader, ReportsAMissingRequiredMember) {
  auto ds = errors_of(R"({"cell": "t", "devices": {"d": {"type": "x"}}})");
  EXPECT_TRUE(has(ds, "", "net"));
}

TEST(CellLoader, ArcsMustNamePlaces) {
  auto ds = errors_of(cell_with(R"({"t": {"in": {"a": 1, "nowhere": 1}, "out": {"elsewhere": 2}}})"));
  EXPECT_TRUE(has(ds, "/net/transitions/t/in/nowhere", "no place \"nowhere\""));
  EXPECT_TRUE(has(ds, "/net/transitions/t/out/elsewhere", "no place \"elsewhere\""));
  EXPECT_EQ(ds.size(), 2u);  // every error, not just the first
}

TEST(CellLoader, TasksMustNameADevice) {
  auto ds = errors_of(cell_with(R"({"pick_raw": {"in": {"a": 1}, "do": {"device": "robotC", "instruction": "pick"}}})"));
  ASSERT_EQ(ds.size(), 1u);
  EXPECT_EQ(ds[0].to_string(), "cells/test.json: /net/transitions/pick_raw/do/device: no device \"robotC\" "
                               "(did you mean \"robotA\"?); the cell's devices: \"robotA\"");
}

TEST(CellLoader, EventTransitionsMustNameADeviceAndCannotAlsoBeTasks) {
  auto ds = errors_of(cell_with(R"({"t": {"in": {"a": 1}, "when": {"device": "eye", "event": "seen"}},
                                    "u": {"in": {"a": 1}, "do": {"device": "robotA", "instruction": "go"}, "when": {"device": "robotA", "event": "x"}}})"));
  EXPECT_TRUE(has(ds, "/net/transitions/t/when/device", "no device \"eye\""));
  EXPECT_TRUE(has(ds, "/net/transitions/u/when", "not both"));
}

TEST(CellLoader, EventsTheNetNamesAreBufferedInAnEventPlaceByDefault) {
  const Cell c = parse_cell(
      R"({"cell": "t", "devices": {"eye": {"type": "sim_device"}, "arm": {"type": "sim_device"}},
    "events": {"eye": {"part_gone": "drop"}, "arm": {"bumped": "fault"}},
    "net": {"places": {"a": {"tokens": 2}, "b": {}},
            "transitions": {"see": {"in": {"a": 1}, "out": {"b": 1}, "when": {"device": "eye", "event": "part_seen"}},
                            "gone": {"in": {"b": 1}, "out": {"a": 1}, "when": {"device": "eye", "event": "part_gone"}}}}})",
      "cells/test.json");
  const EventMeaning* seen = c.find_event("eye", "part_seen");
  ASSERT_NE(seen, nullptr);
  EXPECT_EQ(seen->rule, EventRule::buffer);
  EXPECT_TRUE(seen->named);
  ASSERT_TRUE(seen->place.has_value());
  EXPECT_EQ(c.net.place(*seen->place).name, "events.eye.part_seen");
  EXPECT_EQ(c.net.place(*seen->place).initial, 0u);
  ASSERT_EQ(c.places.size(), c.net.place_count());
  // The event transition consumes the event's token with its other inputs.
  const auto& in = c.net.transition(*c.net.find_transition("see")).in;
  ASSERT_EQ(in.size(), 2u);
  EXPECT_EQ(in[1].place, *seen->place);
  const EventMeaning* gone = c.find_event("eye", "part_gone");
  ASSERT_NE(gone, nullptr);
  EXPECT_EQ(gone->rule, EventRule::drop);
  EXPECT_FALSE(gone->place.has_value());
  EXPECT_EQ(c.net.transition(*c.net.find_transition("gone")).in.size(), 1u);
  const EventMeaning* bumped =
      c.find_event("arm", "bumped");  // a rule for an event the net does not name
  ASSERT_NE(bumped, nullptr);
  EXPECT_EQ(bumped->rule, EventRule::fault);
  EXPECT_FALSE(bumped->named);
  EXPECT_EQ(c.find_event("arm", "other"), nullptr);
}

TEST(CellLoader, EventRulesAreCheckedAndLocated) {
  auto ds = errors_of(R"({"cell": "t", "devices": {"eye": {"type": "sim_device"}},
    "events": {"eyes": {"part_seen": "drop"}, "eye": {"part_seen": "keep", "part_gone": "buffer"}},
    "net": {"places": {"a": {"tokens": 1}, "b": {}, "events.eye.part_moved": {}},
            "transitions": {"see": {"in": {"a": 1}, "out": {"b": 1}, "when": {"device": "eye", "event": "part_seen"}},
                            "moved": {"in": {"b": 1}, "out": {"a": 1}, "when": {"device": "eye", "event": "part_moved"}}}}})");
  EXPECT_TRUE(has(ds, "/events/eyes", "no device \"eyes\" (did you mean \"eye\"?)"));
  EXPECT_TRUE(has(ds, "/events/eye/part_seen", "buffer"));  // the schema's enum: not "keep"
  EXPECT_TRUE(
      has(ds, "/events/eye/part_gone", "no event transition waits for event \"part_gone\""));
  EXPECT_TRUE(has(ds, "/net/transitions/moved/when", "\"events.eye.part_moved\" that keeps event"));
}

TEST(CellLoader, TimeoutsAndFailArcsNeedATask) {
  auto ds = errors_of(cell_with(R"({"t": {"in": {"a": 1}, "timeout_s": 3, "fail": {"b": 1}}})"));
  EXPECT_TRUE(has(ds, "/net/transitions/t/timeout_s", "needs a task"));
  EXPECT_TRUE(has(ds, "/net/transitions/t/fail", "need a task"));
}

TEST(CellLoader, FailureRoutesCompileByCodeAndTheirMistakesAreLocated) {
  const Cell c = parse_cell(
      cell_with(
          R"({"t": {"in": {"a": 1}, "out": {"b": 1}, "do": {"device": "robotA", "instruction": "go"},
                        "fail": {"a": 1}, "on_failure": {"timeout": {"b": 2}, "following_error": {"a": 1, "b": 1}}}})"),
      "/srv/cells/t.json");
  const auto& t = c.net.transition(0);
  ASSERT_EQ(t.fail_routes.size(), 2u);
  EXPECT_EQ(t.fail_routes[0].code, "timeout");
  EXPECT_EQ(t.failure_out("timeout").size(), 1u);
  EXPECT_EQ(t.failure_out("timeout")[0].weight, 2u);
  EXPECT_EQ(t.failure_out("following_error").size(), 2u);
  EXPECT_EQ(&t.failure_out("refused"), &t.fail_out);

  auto ds = errors_of(cell_with(
      R"({"t": {"in": {"a": 1}, "out": {"b": 1}, "do": {"device": "robotA", "instruction": "go"},
                "on_failure": {"Time Out": {"b": 1}, "timeout": {"bb": 1}, "refused": {}}},
          "p": {"in": {"b": 1}, "out": {"a": 1}, "on_failure": {"timeout": {"a": 1}}}})"));
  EXPECT_TRUE(has(ds, "/net/transitions/t/on_failure/Time Out", "is not a failure code"));
  EXPECT_TRUE(
      has(ds, "/net/transitions/t/on_failure/timeout/bb", "no place \"bb\" (did you mean \"b\"?)"));
  EXPECT_TRUE(has(ds, "/net/transitions/t/on_failure/refused", "fewer than 1 properties"));
  EXPECT_TRUE(has(ds, "/net/transitions/p/on_failure", "failure routes need a task"));
}

TEST(CellLoader, TransitionsWithoutInputsAreRefused) {
  auto ds = errors_of(cell_with(R"({"source": {"out": {"a": 1}}})"));
  EXPECT_TRUE(has(ds, "/net/transitions/source/in", "fire forever"));
}

TEST(CellLoader, FinalMarkingsMustNamePlaces) {
  auto ds = errors_of(R"({"cell": "t", "devices": {"d": {"type": "x"}}, "net": {"places": {"a": {}}, "transitions": {"t": {"in": {"a": 1}}}, "final": [{"a": 0, "zz": 1}]}})");
  EXPECT_TRUE(has(ds, "/net/final/0/zz", "no place \"zz\""));
}

TEST(CellLoader, NetErrorsFromTheEngineAreLocated) {
  auto ds = errors_of(R"({"cell": "t", "devices": {"d": {"type": "x"}}, "net": {"places": {"a": {"tokens": 5, "capacity": 2}}, "transitions": {"t": {"in": {"a": 1}}}}})");
  ASSERT_EQ(ds.size(), 1u);
  EXPECT_EQ(ds[0].pointer, "/net/places/a");
}

TEST(CellLoader, ParametersAreSubstitutedAndChecked) {
  const std::string text = R"({"cell": "t", "parameters": {"n": {"default": 4, "minimum": 1, "maximum": 10}},
     "devices": {"d": {"type": "x", "count": "${n}"}},
     "net": {"places": {"a": {"tokens": "${n}"}, "b": {}}, "transitions": {"t": {"in": {"a": 1}, "out": {"b": 1}}},
             "final": [{"b": "${n}"}]}})";
  Cell c = parse_cell(text, "t.json");
  EXPECT_EQ(c.net.place(0).initial, 4u);
  EXPECT_EQ(c.devices[0].config["count"], 4);
  EXPECT_EQ(c.finals.at(0).tokens.at(0).second, 4u);
  Cell c7 = parse_cell(text, "t.json", {{"n", 7}});
  EXPECT_EQ(c7.net.place(0).initial, 7u);

  auto below = errors_of(text, {{"n", 0}});
  EXPECT_TRUE(has(below, "/parameters/n", "below the minimum 1"));
  auto unknown = errors_of(text, {{"m", 3}});
  EXPECT_TRUE(has(unknown, "/parameters", "no parameter \"m\""));
  auto ref = errors_of(R"({"cell": "t", "devices": {"d": {"type": "x"}}, "net": {"places": {"a": {"tokens": "${missing}"}}, "transitions": {"t": {"in": {"a": 1}}}}})");
  EXPECT_TRUE(has(ref, "/net/places/a/tokens", "no parameter \"missing\""));
  auto partial = errors_of(R"({"cell": "t", "devices": {"d": {"type": "x", "n": "pre${x}"}}, "net": {"places": {"a": {}}, "transitions": {"t": {"in": {"a": 1}}}}})");
  EXPECT_TRUE(has(partial, "/devices/d/n", "must be the whole string"));
}

TEST(CellLoader, TheBundledCellsLoad) {
  for (const char* name : {"light-machining.json"}) {
    const Cell c = load_cell(std::string(CELLVISOR_SOURCE_DIR) + "/cells/" + name);
    EXPECT_FALSE(c.finals.empty()) << name;
    EXPECT_GT(c.net.transition_count(), 0u) << name;
  }
}

TEST(JsonSchema, ReportsLeafViolationsWithPointers) {
  JsonSchema schema(Json::parse(R"({"type": "object", "required": ["at"], "additionalProperties": false,
                                    "properties": {"at": {"type": "string"}, "speed": {"type": "number", "maximum": 1}}})"));
  EXPECT_TRUE(schema.validate(Json::parse(R"({"at": "slot1"})")).empty());
  auto v = schema.validate(Json::parse(R"({"at": 3, "speed": 2})"));
  ASSERT_GE(v.size(), 2u);
  bool at = false, speed = false;
  for (const auto& x : v) {
    at |= x.pointer == "/at";
    speed |= x.pointer == "/speed";
  }
  EXPECT_TRUE(at && speed);
  EXPECT_THROW(JsonSchema(Json::parse(R"({"type": 12})")), std::invalid_argument);
}

TEST(JsonSchema, SaysBoundsAndMissingMembersInWords) {
  JsonSchema schema(Json::parse(R"({"type": "object", "required": ["at", "n"],
      "properties": {"at": {"type": "string", "description": "a frame"},
                     "speed": {"type": "number", "minimum": 0, "maximum": 1.5},
                     "n": {"type": "integer", "exclusiveMinimum": 0, "exclusiveMaximum": 10}}})"));
  std::map<std::string, std::string> by_pointer;
  for (const auto& v : schema.validate(Json::parse(R"({"speed": 2, "n": 10})")))
    by_pointer[v.pointer] = v.message;
  EXPECT_EQ(by_pointer["/speed"], "2 is above the maximum 1.5");
  EXPECT_EQ(by_pointer["/n"], "10 is not below 10");
  EXPECT_EQ(by_pointer[""], R"(missing required member "at" (a frame))");
  by_pointer.clear();
  for (const auto& v : schema.validate(Json::parse(R"({"at": "x", "speed": -1, "n": 0})")))
    by_pointer[v.pointer] = v.message;
  EXPECT_EQ(by_pointer["/speed"], "-1 is below the minimum 0");
  EXPECT_EQ(by_pointer["/n"], "0 is not above 0");
}

TEST(CellLoader, PatchesSetValuesAtPointersBeforeValidation) {
  const std::string text = cell_with(R"({"t": {"in": {"a": 1}, "out": {"b": 1}}})");
  Cell c = parse_cell(text, "t.json", {}, {{"/net/places/a/tokens", 5}, {"/devices/robotA/speed", 0.5}});
  EXPECT_EQ(c.net.place(0).initial, 5u);
  EXPECT_EQ(c.devices[0].config["speed"], 0.5);
  try {
    parse_cell(text, "t.json", {}, {{"/net/nothing/here", 1}, {"/net/places/a/tokens", "many"}});
    FAIL();
  } catch (const CellError& e) {
    // A patch that cannot be set does not hide what the schema finds in the one that was.
    ASSERT_EQ(e.diagnostics().size(), 2u) << e.what();
    EXPECT_EQ(e.diagnostics()[0].pointer, "/net/nothing/here");
    EXPECT_EQ(e.diagnostics()[1].pointer, "/net/places/a/tokens");
  }
  try {
    parse_cell(text, "t.json", {}, {{"/net/places/a/tokens", "many"}});
    FAIL();
  } catch (const CellError& e) {
    EXPECT_EQ(e.diagnostics().at(0).pointer, "/net/places/a/tokens");  // the schema sees the patch
  }
}

TEST(CellLoader, TakesTheNetFromAPnmlFileWithBindingsFromTheCell) {
  // Export the bundled cell's net, then load a cell that takes its structure from the file.
  const Cell original = load_cell(std::string(CELLVISOR_SOURCE_DIR) + "/cells/light-machining.json");
  const std::string dir = ::testing::TempDir();
  {
    std::ofstream(dir + "/lm.pnml") << petri::write_pnml(original.net);
  }
  Json bindings = Json::object();
  Json places = Json::object();
  for (petri::TransitionId t = 0; t < original.net.transition_count(); ++t) {
    const auto& info = original.transitions[t];
    if (!info.step) continue;
    bindings[original.net.transition(t).name] = {
        {"do", {{"device", info.step->device}, {"instruction", info.step->instruction}, {"args", info.step->args}}}};
  }
  for (petri::PlaceId p = 0; p < original.net.place_count(); ++p)
    if (original.places[p].kind == PlaceKind::workpiece) places[original.net.place(p).name] = {{"kind", "workpiece"}};
  Json doc = {{"cell", "from-pnml"},
              {"devices", Json::parse(std::ifstream(std::string(CELLVISOR_SOURCE_DIR) + "/cells/light-machining.json"))["devices"]},
              {"net", {{"pnml", "lm.pnml"}, {"places", places}, {"transitions", bindings}, {"final", {{{"fixture.done", 4}}}}}}};
  const Cell c = parse_cell(doc.dump(), dir + "/cell.json");
  ASSERT_EQ(c.net.place_count(), original.net.place_count());
  ASSERT_EQ(c.net.transition_count(), original.net.transition_count());
  for (petri::TransitionId t = 0; t < c.net.transition_count(); ++t) {
    const auto &a = c.net.transition(t), &b = original.net.transition(t);
    EXPECT_EQ(a.name, b.name);
    EXPECT_EQ(a.in.size(), b.in.size()) << a.name;
    EXPECT_EQ(a.out.size(), b.out.size()) << a.name;
    EXPECT_EQ(a.inhibit.size(), b.inhibit.size()) << a.name;
    EXPECT_EQ(a.priority, b.priority) << a.name;
    EXPECT_EQ(a.task, b.task) << a.name;
  }
  for (petri::PlaceId p = 0; p < c.net.place_count(); ++p) {
    EXPECT_EQ(c.net.place(p).initial, original.net.place(p).initial);
    EXPECT_EQ(c.places[p].kind, original.places[p].kind) << c.net.place(p).name;
  }

  // A binding for a transition the file does not have, an arc given twice, a task left unbound.
  doc["net"]["transitions"]["teleport"] = {{"do", {{"device", "robotA"}, {"instruction", "pick"}}}};
  doc["net"]["transitions"]["S_to_B"]["in"] = {{"stage.idle", 1}};
  doc["net"]["transitions"].erase("B_mill");
  auto ds = errors_of_file(doc.dump(), dir + "/cell.json");
  EXPECT_TRUE(has(ds, "/net/transitions/teleport", "no transition \"teleport\" in lm.pnml"));
  EXPECT_TRUE(has(ds, "/net/transitions/S_to_B/in", "comes from lm.pnml"));
  EXPECT_TRUE(has(ds, "/net/transitions/B_mill", "marks it a task"));

  doc["net"]["pnml"] = "missing.pnml";
  auto missing = errors_of_file(doc.dump(), dir + "/cell.json");
  ASSERT_FALSE(missing.empty());
  EXPECT_EQ(missing[0].pointer, "/net/pnml");
}

TEST(CellLoader, PropertiesAndZonesNameTheirPlacesAndTransitionsWithPointers) {
  const std::string cell = R"({"cell": "p", "devices": {"robotA": {"type": "sim_device"}},
    "net": {"places": {"a": {"tokens": 1}, "b": {}}, "transitions": {"ab": {"in": {"a": 1}, "out": {"b": 1}}}},
    "zones": {"z": {"places": ["a", "nowhere"], "exclusive": true}},
    "properties": {"bad_place": {"invariant": {"<=": [{"sum": ["a", "nope"]}, 1]}},
                   "bad_transition": {"possibly": {"enabled": "ba"}},
                   "bad_op": {"sometimes": true},
                   "good": {"invariant": {"<=": [{"sum": ["a", "b"]}, 1]}}}})";
  const auto ds = errors_of(cell);
  EXPECT_TRUE(has(ds, "/zones/z/places/1", "no place \"nowhere\""));
  EXPECT_TRUE(has(ds, "/properties/bad_place/invariant/<=/0/sum/1", "no place \"nope\""));
  EXPECT_TRUE(has(ds, "/properties/bad_transition/possibly/enabled", "no transition \"ba\""));
  EXPECT_TRUE(has(ds, "/properties/bad_op/sometimes", "unknown operator \"sometimes\""));
  EXPECT_EQ(ds.size(), 4u);
}

TEST(CellLoader, AnExclusiveZoneIsAnInvariantAndPropertiesTakeParameters) {
  const Cell c = parse_cell(
      R"({"cell": "p", "devices": {"robotA": {"type": "sim_device"}}, "parameters": {"n": {"default": 3}},
    "net": {"places": {"a": {"tokens": "${n}"}, "b": {}}, "transitions": {"ab": {"in": {"a": 1}, "out": {"b": 1}}}},
    "zones": {"z": {"places": ["a", "b"], "exclusive": true}, "open": {"places": ["a"]}},
    "properties": {"all_moved": {"possibly": {"==": ["b", "${n}"]}}}})",
      "/tmp/p.json");
  ASSERT_EQ(c.properties.size(), 2u);
  EXPECT_EQ(c.properties[0].name, "all_moved");
  EXPECT_EQ(c.properties[0].formula.to_string(c.net), "EF (b == 3)");
  EXPECT_EQ(c.properties[1].name, "zone z");
  EXPECT_EQ(c.properties[1].formula.to_string(c.net), "AG (a + b <= 1)");
  EXPECT_EQ(c.property_pointers[1], "/zones/z");
}

TEST(CellLoader, DeviceFaultRoutesCompileByCodeAndTheirMistakesAreLocated) {
  const std::string places =
      R"("places": {"a": {"tokens": 1}, "b": {}, "robotA.fault": {}, "w": {"kind": "workpiece"}})";
  auto with_on_fault = [&](const std::string& on_fault) {
    return R"({"cell": "t", "devices": {"robotA": {"type": "sim_device", "on_fault": )" + on_fault +
           R"(}}, "net": {)" + places +
           R"(, "transitions": {"t": {"in": {"a": 1}, "out": {"b": 1}, "do": {"device": "robotA", "instruction": "go"}},
                               "r": {"in": {"robotA.fault": 1}, "out": {"b": 1}, "do": {"device": "robotA", "instruction": "reset_fault"}}}}})";
  };
  const Cell c = parse_cell(
      with_on_fault(
          R"({"following_error": {"robotA.fault": 1}, "bus": "abort", "*": {"robotA.fault": 2}})"),
      "/srv/cells/t.json");
  const DeviceSpec& d = c.devices.at(0);
  ASSERT_EQ(d.fault_routes.size(), 3u);
  auto fe = d.fault_outcome("following_error");
  ASSERT_TRUE(fe.route);
  EXPECT_EQ(fe.route->code, "following_error");
  ASSERT_EQ(fe.route->out.size(), 1u);
  EXPECT_EQ(c.net.place(fe.route->out[0].place).name, "robotA.fault");
  EXPECT_FALSE(d.fault_outcome("bus").route);
  EXPECT_EQ(d.fault_outcome("bus").rule, FaultRule::abort);
  auto other = d.fault_outcome("heartbeat_lost");
  ASSERT_TRUE(other.route);
  EXPECT_EQ(other.route->code, "*");
  EXPECT_EQ(other.route->out[0].weight, 2u);
  // Safety faults and the watchdog are never routed, not even by "*": an unnamed safety fault
  // aborts, the watchdog goes by the rule for codes without a route (hold).
  EXPECT_FALSE(d.fault_outcome("emergency").route);
  EXPECT_EQ(d.fault_outcome("emergency").rule, FaultRule::abort);
  EXPECT_FALSE(d.fault_outcome("watchdog").route);
  EXPECT_EQ(d.fault_outcome("watchdog").rule, FaultRule::hold);
  // The string form keeps its meaning for every code.
  const Cell s = parse_cell(with_on_fault(R"("abort")"), "/srv/cells/t.json");
  EXPECT_EQ(s.devices.at(0).fault_outcome("anything").rule, FaultRule::abort);
  EXPECT_EQ(s.devices.at(0).fault_outcome("emergency").rule, FaultRule::abort);
  EXPECT_FALSE(s.devices.at(0).fault_outcome("anything").route);

  auto ds = errors_of(with_on_fault(
      R"({"emergency": {"robotA.fault": 1}, "watchdog": {"robotA.fault": 1}, "Bus Off": "hold",
          "heartbeat_lost": {"robotA.falt": 1}, "bus": {"w": 1}, "refused": "pause", "stall": {}})"));
  EXPECT_TRUE(has(ds, "/devices/robotA/on_fault/emergency",
                  "is a safety fault (an emergency stop): it must stop the cell, so it cannot be "
                  "routed into the net"));
  EXPECT_TRUE(has(ds, "/devices/robotA/on_fault/watchdog", "cannot be routed into the net"));
  EXPECT_TRUE(has(ds, "/devices/robotA/on_fault/Bus Off", "is not a fault code"));
  EXPECT_TRUE(has(ds, "/devices/robotA/on_fault/heartbeat_lost/robotA.falt",
                  "no place \"robotA.falt\" (did you mean \"robotA.fault\"?)"));
  EXPECT_TRUE(has(ds, "/devices/robotA/on_fault/bus/w", "a device fault brings no workpiece"));
  EXPECT_TRUE(has(ds, "/devices/robotA/on_fault/refused", "\"hold\""));
  EXPECT_TRUE(has(ds, "/devices/robotA/on_fault/stall", "fewer than 1 properties"));
}

TEST(CellLoader, ResetFaultTakesNoArguments) {
  CellDraft draft = inspect_cell(
      cell_with(
          R"({"r": {"in": {"a": 1}, "out": {"b": 1}, "do": {"device": "robotA", "instruction": "reset_fault", "args": {"hard": true}}}})"),
      "cells/test.json");
  ASSERT_TRUE(draft.diagnostics.empty());
  DeviceCheckInput in;
  in.described["robotA"] = DeviceDescription{};
  auto ds = check_bindings(draft.cell, in);
  EXPECT_TRUE(has(ds, "/net/transitions/r/do/args",
                  "reset_fault is the supervisor's own instruction and takes no arguments"));
  draft = inspect_cell(
      cell_with(
          R"({"r": {"in": {"a": 1}, "out": {"b": 1}, "do": {"device": "robotA", "instruction": "reset_fault"}}})"),
      "cells/test.json");
  EXPECT_TRUE(check_bindings(draft.cell, in).empty());
}

// A line's handovers: each names a workpiece place, outgoing places have no output arcs, one
// handover per place and per name, and an incoming one says how many workpieces a run expects.
TEST(CellLoader, HandoversNameWorkpiecePlacesAndTheirMistakesAreLocated) {
  const std::string places = R"({"raw": {"tokens": "${n}", "kind": "workpiece"},
      "done": {"kind": "workpiece"}, "in": {"kind": "workpiece"}, "counter": {}})";
  auto cell = [&](const std::string& handovers, const std::string& more_transitions = "") {
    return R"({"cell": "t", "parameters": {"n": {"default": 2}},
      "devices": {"robotA": {"type": "sim_device"}}, "handovers": )" + handovers + R"(,
      "net": {"places": )" + places + R"(, "transitions": {
        "work": {"in": {"raw": 1}, "out": {"done": 1}, "do": {"device": "robotA", "instruction": "go"}},
        "take": {"in": {"in": 1}, "out": {"counter": 1}} )" + more_transitions + R"(},
      "final": [{"done": "${n}"}]}})";
  };
  const Cell c = parse_cell(cell(R"([{"place": "done", "to": "line/next/in"},
                                     {"place": "in", "from": "line/prev/in", "expect": "${n}"}])"),
                            "cells/t.json");
  ASSERT_EQ(c.handovers.size(), 2u);
  EXPECT_TRUE(c.handovers[0].outgoing);
  EXPECT_EQ(c.handovers[0].name, "line/next/in");
  EXPECT_EQ(c.net.place(c.handovers[0].place).name, "done");
  EXPECT_FALSE(c.handovers[1].outgoing);
  EXPECT_EQ(c.handovers[1].expect, 2u);  // the parameter's value
  EXPECT_EQ(c.find_handover(c.handovers[1].place), &c.handovers[1]);
  // The analysis feeds the incoming place from a place of its own, `expect` tokens.
  const petri::Net analysed = analysed_net(c);
  ASSERT_EQ(analysed.place_count(), c.net.place_count() + 1);
  EXPECT_EQ(analysed.place(c.net.place_count()).name, "handover in");
  EXPECT_EQ(analysed.place(c.net.place_count()).initial, 2u);
  EXPECT_EQ(analysed.transition(c.net.transition_count()).name, "handover into in");
  // A net that already has those names: the analysis takes others.
  std::string taken = cell(R"([{"place": "in", "from": "line/prev/in", "expect": 1}])");
  taken.replace(taken.find(R"("counter": {})"), 13, R"("counter": {}, "handover in": {})");
  const petri::Net again = analysed_net(parse_cell(taken, "cells/t.json"));
  EXPECT_EQ(again.place(again.place_count() - 1).name, "handover in'");

  auto e = errors_of(cell(R"([{"place": "counter", "to": "line/next/in"}])"));
  EXPECT_TRUE(has(e, "/handovers/0/place", "is not a workpiece place"));
  e = errors_of(cell(R"([{"place": "dnoe", "to": "line/next/in"}])"));
  EXPECT_TRUE(has(e, "/handovers/0/place", "did you mean \"done\""));
  e = errors_of(cell(R"([{"place": "raw", "to": "line/next/in"}])"));
  EXPECT_TRUE(has(e, "/handovers/0/place", "it is an input of \"work\""));
  e = errors_of(cell(R"([{"place": "done", "to": "line/next/in"}, {"place": "done", "to": "line/x"}])"));
  EXPECT_TRUE(has(e, "/handovers/1/place", "already has a handover"));
  e = errors_of(cell(R"([{"place": "done", "to": "line/a"}, {"place": "in", "from": "line/a", "expect": 1}])"));
  EXPECT_TRUE(has(e, "/handovers/1/from", "does not hand workpieces over to itself"));
  // The schema: an incoming handover needs "expect", a name is a topic path.
  e = errors_of(cell(R"([{"place": "in", "from": "line/prev/in"}])"));
  EXPECT_FALSE(e.empty());
  e = errors_of(cell(R"([{"place": "done", "to": "line//in"}])"));
  EXPECT_FALSE(e.empty());
}
