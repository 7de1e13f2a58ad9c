// Task and inventory files: the shipped ones load and match their JSON Schemas; bad files are
// refused with the file and JSON pointer of the fault; a task derived from the light-machining
// cell names every frame Robot A works at.
#include <gtest/gtest.h>

#include <cellvisor/design/space.hpp>
#include <cellvisor/design/task.hpp>
#include <cellvisor/kinematics/assembly.hpp>
#include <cellvisor/kinematics/error.hpp>
#include <cellvisor/kinematics/model.hpp>
#if CELLVISOR_HAVE_CELL_SCHEMA
#include <cellvisor/server/json_schema.hpp>
#endif
#include <filesystem>
#include <nlohmann/json.hpp>

#include "support/run.hpp"

using namespace cellvisor::design;
using cellvisor::kinematics::KinematicsError;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {

const fs::path kCells = fs::path(CELLVISOR_SOURCE_DIR) / "cells";

json read(const fs::path& p) {
  return json::parse(cellvisor::test::read_file(p.string()));
}

std::string task_error(const json& doc) {
  try {
    Task::from_json(doc, "t.json");
  } catch (const KinematicsError& e) {
    return e.what();
  }
  return "";
}

std::string inventory_error(const json& doc) {
  try {
    Inventory::from_json(doc, "i.json", kCells / "inventories");
  } catch (const KinematicsError& e) {
    return e.what();
  }
  return "";
}

json minimal_task() {
  return json{{"task", "t"}, {"poses", json::array({{{"name", "a"}, {"xyz", {0.3, 0, 0.2}}}})}};
}

}  // namespace

#if CELLVISOR_HAVE_CELL_SCHEMA
TEST(DesignFiles, ShippedFilesMatchTheirSchemas) {
  const cellvisor::server::JsonSchema task_schema(read(kCells / "tasks" / "task.schema.json"));
  const cellvisor::server::JsonSchema inv_schema(
      read(kCells / "inventories" / "inventory.schema.json"));
  int tasks = 0, inventories = 0;
  for (const auto& e : fs::directory_iterator(kCells / "tasks")) {
    if (e.path().filename() == "task.schema.json") continue;
    const auto v = task_schema.validate(read(e.path()));
    EXPECT_TRUE(v.empty()) << e.path() << ": "
                           << (v.empty() ? "" : v.front().pointer + " " + v.front().message);
    EXPECT_NO_THROW(Task::load_file(e.path())) << e.path();
    ++tasks;
  }
  for (const auto& e : fs::directory_iterator(kCells / "inventories")) {
    if (e.path().filename() == "inventory.schema.json") continue;
    const auto v = inv_schema.validate(read(e.path()));
    EXPECT_TRUE(v.empty()) << e.path() << ": "
                           << (v.empty() ? "" : v.front().pointer + " " + v.front().message);
    EXPECT_NO_THROW(Inventory::load_file(e.path())) << e.path();
    ++inventories;
  }
  EXPECT_GE(tasks, 1);
  EXPECT_GE(inventories, 1);
  // The loader refuses what the schema refuses (a sample of each kind).
  json bad = minimal_task();
  bad["poses"][0]["xyz"] = {0, 0};
  EXPECT_FALSE(task_schema.validate(bad).empty());
  EXPECT_EQ(task_error(bad), "t.json#/poses/0/xyz: expected an array of 3 numbers");
}
#endif

TEST(DesignFiles, TaskErrorsNameTheFileAndPointer) {
  EXPECT_EQ(task_error(minimal_task()), "");
  json t = minimal_task();
  t.erase("poses");
  EXPECT_EQ(task_error(t), "t.json#/: missing \"poses\"");
  t = minimal_task();
  t["poses"][0]["position_tolerance"] = -1;
  EXPECT_EQ(task_error(t), "t.json#/poses/0/position_tolerance: must be positive");
  t = minimal_task();
  t["poses"].push_back(t["poses"][0]);
  EXPECT_EQ(task_error(t), "t.json#/poses/1/name: a second pose named \"a\"");
  t = minimal_task();
  t["paths"] = json::array({{{"from", "a"}, {"to", "b"}}});
  EXPECT_EQ(task_error(t), "t.json#/paths/0/to: no pose \"b\"");
  t = minimal_task();
  t["keep_out"] = json::array({{{"name", "k"}, {"min", {0, 0, 1}}, {"max", {1, 1, 0}}}});
  EXPECT_EQ(task_error(t), "t.json#/keep_out/0/max: each max must be above its min");
  t = minimal_task();
  t["colour"] = "red";
  EXPECT_EQ(task_error(t), "t.json#/colour: unknown member \"colour\"");
  t = minimal_task();
  t["base"] = {
      {"search", {{"min", {0, 0, 0}}, {"max", {0, 0, 1}}, {"steps", {1, 1, 99999999999}}}}};
  EXPECT_EQ(task_error(t), "t.json#/base/search/steps/2: must be between 1 and 64");
  t = minimal_task();
  t["ik_attempts"] = 1e300;
  EXPECT_EQ(task_error(t), "t.json#/ik_attempts: expected an integer");
}

TEST(DesignFiles, PathsAndBaseSearchExpand) {
  json t = minimal_task();
  t["poses"].push_back({{"name", "b"}, {"xyz", {0.3, 0.4, 0.2}}});
  t["paths"] = json::array({{{"from", "a"}, {"to", "b"}, {"samples", 3}}});
  t["base"] = {{"search", {{"min", {0, 0, 0}}, {"max", {0, 0, 0.2}}, {"steps", {1, 1, 3}}}}};
  const Task task = Task::from_json(t, "t.json");
  ASSERT_EQ(task.poses.size(), 5u);
  EXPECT_EQ(task.declared_poses, 2);
  EXPECT_EQ(task.poses[3].name, "a->b#2");
  EXPECT_NEAR(task.poses[3].pose.p.y(), 0.2, 1e-12);  // the middle of three samples
  ASSERT_EQ(task.base_offsets.size(), 3u);
  EXPECT_NEAR(task.base_offsets[1].z(), 0.1, 1e-12);
}

TEST(DesignFiles, InventoryErrorsNameTheFileAndPointer) {
  const json good = read(kCells / "inventories" / "table4.json");
  EXPECT_EQ(inventory_error(good), "");
  json i = good;
  i["modules"]["revolute-99"] = 1;
  EXPECT_EQ(inventory_error(i).rfind(
                "i.json#/modules/revolute-99: no module \"revolute-99\" in catalog", 0),
            0u)
      << inventory_error(i);
  i = good;
  i["modules"]["revolute-70"] = -2;
  EXPECT_EQ(inventory_error(i), "i.json#/modules/revolute-70: must be between 0 and 1000");
  i = good;
  i["modules"]["passive-rotary-70"] = 1;
  EXPECT_EQ(inventory_error(i),
            "i.json#/modules/passive-rotary-70: module \"passive-rotary-70\" (passive_rotary) "
            "cannot take part in a "
            "serial chain of the search space");
  i = good;
  i["base"] = "revolute-70";
  EXPECT_EQ(inventory_error(i), "i.json#/base: module \"revolute-70\" is not a base with one port");
  i = good;
  i["catalog"] = "nowhere.json";
  EXPECT_EQ(inventory_error(i).rfind("i.json#/catalog: cannot load catalog: ", 0), 0u)
      << inventory_error(i);
  i = good;
  i["rules"]["max_joints"] = 0;
  EXPECT_EQ(inventory_error(i), "i.json#/rules/max_joints: must be between 1 and 8");
  i = good;
  i["modules"].erase("gripper-70");
  EXPECT_EQ(inventory_error(i), "i.json#/modules: no tool (gripper) available");
}

TEST(DesignFiles, ASmallSpaceHasTheDesignsCountedByHand) {
  // Two revolute-90, one 100 mm link, one angular link, angles 0 and 90 degrees. One joint: one
  // design. Two joints: after a revolute joint the connector is a bend alone, the link alone,
  // the link then a bend, or a bend then the link (the bend after the joint is not turned: a
  // zero offset); two bends would need two angular links.
  const json inv = {
      {"inventory", "small"},
      {"catalog", "../modules/catalog.json"},
      {"base", "base-90"},
      {"modules",
       {{"revolute-90", 2}, {"cylindrical-90-100", 1}, {"angular-90", 1}, {"gripper-90", 1}}},
      {"rules", {{"min_joints", 1}, {"max_joints", 2}, {"angles_deg", {0, 90}}}}};
  const Inventory inventory = Inventory::from_json(inv, "small.json", kCells / "inventories");
  const SearchSpace space(inventory);
  EXPECT_EQ(space.count(1), 1u);
  EXPECT_EQ(space.count(2), 4u);
  EXPECT_EQ(space.size(), 5u);
  std::vector<std::string> seen;
  space.enumerate(
      2, [&](const Design& d) { return seen.push_back(space.describe(d)), true; },
      [](const Design&, int) { return false; });
  EXPECT_EQ(seen,
            (std::vector<std::string>{"revolute-90 | bend(0) | revolute-90",
                                      "revolute-90 | cylindrical-90-100 | revolute-90",
                                      "revolute-90 | cylindrical-90-100 bend(0) | revolute-90",
                                      "revolute-90 | bend(0) cylindrical-90-100 | revolute-90"}));
  // Every design is an ordinary assembly the kinematics library loads.
  space.enumerate(
      2,
      [&](const Design& d) {
        const json aim = space.to_assembly(d, "x", inventory.catalog_path.string());
        EXPECT_NO_THROW(cellvisor::kinematics::generate_model(
            cellvisor::kinematics::AssemblyIncidenceMatrix::from_json(aim, *inventory.catalog,
                                                                      "x")))
            << aim.dump();
        return true;
      },
      [](const Design&, int) { return false; });
}

TEST(DesignFiles, TaskFromTheLightMachiningCell) {
  const json t = task_from_cell(kCells / "light-machining-modular.json", "robotA");
  const Task task = Task::from_json(t, "derived");
  std::vector<std::string> names;
  for (const auto& p : task.poses) names.push_back(p.name);
  std::sort(names.begin(), names.end());
  EXPECT_EQ(names, (std::vector<std::string>{"fixture.pick", "fixture.pick+approach",
                                             "fixture.pick+pitch", "fixture.pick+pitch+approach",
                                             "fixture.return", "fixture.return+approach",
                                             "stage.nest_A", "stage.nest_A+approach"}));
  for (const auto& p : task.poses) {
    if (p.name == "fixture.pick+approach") {
      EXPECT_NEAR(p.pose.p.z(), 0.12 + 0.1, 1e-12);
    }
    if (p.name == "fixture.pick+pitch") {
      EXPECT_NEAR(p.pose.p.y(), -0.35 - 0.18, 1e-12);
    }
    EXPECT_NEAR(p.pose.R.col(2).z(), -1.0, 1e-9) << p.name;  // the tool points down
  }
  try {
    task_from_cell(kCells / "light-machining-modular.json", "robotC");
    ADD_FAILURE() << "no error";
  } catch (const KinematicsError& e) {
    EXPECT_NE(
        std::string(e.what()).find("light-machining-modular.json#/devices: missing \"robotC\""),
        std::string::npos)
        << e.what();
  }
}
