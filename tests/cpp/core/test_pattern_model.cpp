// Pattern model: the built-in iPhone model loads with the published geometry, and
// every kind of malformed file is refused with a message naming file and problem.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>

#include "patterntrack/pattern_model.h"

namespace {

const std::string kIphone = std::string(PT_PATTERNS_DIR) + "/iphone-lidar.json";

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

std::string load_error(const std::string& text, const std::string& phase = "") {
  try {
    pt::PatternModel::from_json_text(text, "bad.json", phase);
  } catch (const pt::PatternModelError& e) {
    return e.what();
  }
  return "";
}

TEST(PatternModel, BuiltinIphoneHasPublishedShape) {
  const auto m = pt::PatternModel::from_file(kIphone);
  EXPECT_EQ(m.name(), "iphone-lidar");
  EXPECT_EQ(m.lattice().size(), 576u);
  ASSERT_EQ(m.size(), 144u);
  EXPECT_EQ(m.squares().size(), 81u);
  for (const auto& d : m.dots()) EXPECT_NEAR(d.ray.norm(), 1.0, 1e-12);
  // Phase rows are 2, 6, 10, 14 of every minigrid.
  std::set<int> rows;
  for (const auto& d : m.dots()) rows.insert(d.row);
  EXPECT_EQ(rows, (std::set<int>{2, 6, 10, 14}));
}

TEST(PatternModel, EveryPhaseAndTheWholeLatticeLoad) {
  for (int k = 0; k < 4; ++k) {
    const std::string name = "rows-" + std::to_string(k) + "-" + std::to_string(k + 4) + "-" +
                             std::to_string(k + 8) + "-" + std::to_string(k + 12);
    const auto m = pt::PatternModel::from_file(kIphone, name);
    ASSERT_EQ(m.size(), 144u) << name;
    EXPECT_EQ(m.squares().size(), 81u) << name;
    for (const auto& d : m.dots()) EXPECT_EQ(d.row % 4, k) << name;
  }
  const auto all = pt::PatternModel::from_file(kIphone, "all");
  ASSERT_EQ(all.size(), 576u);
  EXPECT_EQ(all.squares().size(), 324u);
  for (std::size_t i = 0; i < all.size(); ++i)
    EXPECT_EQ(all.dots()[i].lattice_id, static_cast<int>(i));
}

TEST(PatternModel, UnitSquareSpansPublishedPitch) {
  // A unit square is 1 dx by 2 dy = 1.0 by 1.24 pitch units on the plane; near the
  // axis that is about 0.0635 rad by 0.0787 rad (the sphere map stretches the edges).
  const auto m = pt::PatternModel::from_file(kIphone);
  const auto& r = m.rays();
  for (const auto& s : m.squares()) {
    const auto& d = m.dots();
    EXPECT_NEAR((d[s[1]].plane - d[s[0]].plane).norm(), 1.0, 1e-9);
    EXPECT_NEAR((d[s[3]].plane - d[s[0]].plane).norm(), 1.24, 1e-9);
    EXPECT_NEAR((d[s[2]].plane - d[s[3]].plane).norm(), 1.0, 1e-9);
    if (d[s[0]].minigrid_x == 0 && d[s[0]].minigrid_y == 0) {
      EXPECT_NEAR(std::acos(r.col(s[0]).dot(r.col(s[1]))), 0.0635, 0.002);
      EXPECT_NEAR(std::acos(r.col(s[0]).dot(r.col(s[3]))), 0.0787, 0.002);
    }
  }
}

TEST(PatternModel, FieldOfViewIsAbout40By55Degrees) {
  const auto m = pt::PatternModel::from_file(kIphone);
  const auto& r = m.rays();
  const double fx = std::asin(r.row(0).maxCoeff()) - std::asin(r.row(0).minCoeff());
  const double fy = std::asin(r.row(1).maxCoeff()) - std::asin(r.row(1).minCoeff());
  EXPECT_NEAR(fx * 180 / M_PI, 43, 5);
  EXPECT_NEAR(fy * 180 / M_PI, 53, 5);
}

TEST(PatternModel, MissingFileNamesThePath) {
  try {
    pt::PatternModel::from_file("/nonexistent/model.json");
    FAIL() << "expected PatternModelError";
  } catch (const pt::PatternModelError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/model.json"), std::string::npos);
  }
}

TEST(PatternModel, TruncatedFileIsRefused) {
  const std::string text = read_text(kIphone);
  const std::string err = load_error(text.substr(0, text.size() / 2));
  EXPECT_NE(err.find("bad.json"), std::string::npos) << err;
  EXPECT_NE(err.find("not valid JSON"), std::string::npos) << err;
}

// The phase the malformed-file tests edit, and load explicitly.
const std::string kEditedPhase = "rows-2-6-10-14";

nlohmann::json& edited_phase(nlohmann::json& j) {
  for (auto& p : j["phases"])
    if (p["name"] == kEditedPhase) return p;
  throw std::runtime_error("built-in model has no phase " + kEditedPhase);
}

// Edits the built-in model as JSON and returns the loader's message.
template <typename Edit>
std::string error_after(Edit edit) {
  auto j = nlohmann::json::parse(read_text(kIphone));
  edit(j);
  return load_error(j.dump(), kEditedPhase);
}

TEST(PatternModel, NonUnitRayIsRefused) {
  const auto err = error_after([](auto& j) { j["lattice"][3]["ray"][0] = 0.5; });
  EXPECT_NE(err.find("lattice[3].ray is not a unit vector"), std::string::npos) << err;
}

TEST(PatternModel, NanRayIsRefused) {
  // JSON has no NaN; a string in its place is the closest malformed input.
  const auto err = error_after([](auto& j) { j["lattice"][3]["ray"][1] = "nan"; });
  EXPECT_NE(err.find("lattice[3].ray[1] is not a number"), std::string::npos) << err;
}

TEST(PatternModel, DuplicateDotIsRefused) {
  const auto err = error_after([](auto& j) { j["lattice"][1]["col"] = 0; });
  EXPECT_NE(err.find("repeats another dot"), std::string::npos) << err;
}

TEST(PatternModel, RepeatedPhaseDotIsRefused) {
  const auto err = error_after(
      [](auto& j) { edited_phase(j)["lattice_ids"][1] = edited_phase(j)["lattice_ids"][0]; });
  EXPECT_NE(err.find("repeats dot"), std::string::npos) << err;
}

TEST(PatternModel, SquareOutsideThePhaseIsRefused) {
  const auto err = error_after([](auto& j) { edited_phase(j)["squares"][0][2] = 999; });
  EXPECT_NE(err.find("squares[0] names a dot outside the phase"), std::string::npos) << err;
}

TEST(PatternModel, BrokenWindingIsRefused) {
  const auto err = error_after([](auto& j) {
    auto& s = edited_phase(j)["squares"][5];
    std::swap(s[0], s[1]);
  });
  EXPECT_NE(err.find("squares[5]"), std::string::npos) << err;
}

TEST(PatternModel, SquareAcrossMinigridsIsRefused) {
  const auto err = error_after([](auto& j) { edited_phase(j)["squares"][0][2] = 21; });
  EXPECT_NE(err.find("squares[0]"), std::string::npos) << err;
}

TEST(PatternModel, WrongFormatIsRefused) {
  const auto err = error_after([](auto& j) { j["format"] = "something-else/2"; });
  EXPECT_NE(err.find("format"), std::string::npos) << err;
}

TEST(PatternModel, MissingFieldIsNamed) {
  const auto err = error_after([](auto& j) { j["lattice"][7].erase("plane"); });
  EXPECT_NE(err.find("lattice[7] has no \"plane\""), std::string::npos) << err;
}

TEST(PatternModel, UnknownPhaseIsRefused) {
  try {
    pt::PatternModel::from_file(kIphone, "no-such-phase");
    FAIL();
  } catch (const pt::PatternModelError& e) {
    EXPECT_NE(std::string(e.what()).find("no-such-phase"), std::string::npos);
  }
}

}  // namespace

TEST(PatternModel, FourPhasesOfRowsModFourAndTheWholeLattice) {
  const auto all = pt::PatternModel::from_file(kIphone, "all");
  EXPECT_EQ(all.format(), "patterntrack-pattern/2");
  ASSERT_EQ(all.size(), 576u);
  EXPECT_EQ(all.squares().size(), 4u * 81u);
  EXPECT_EQ(all.phase_indices(), (std::vector<int>{0, 1, 2, 3}));
  for (std::size_t i = 0; i < all.size(); ++i) {
    EXPECT_EQ(all.dots()[i].lattice_id, static_cast<int>(i));  // lattice order
    EXPECT_EQ(all.dots()[i].phase, all.dots()[i].row % 4);
  }
  int singles = 0;
  for (const auto& ph : all.phases()) {
    if (ph.index < 0) continue;
    ++singles;
    const auto m = all.select(ph.name);
    EXPECT_EQ(m.size(), 144u);
    EXPECT_EQ(m.phase_indices(), (std::vector<int>{ph.index}));
    EXPECT_EQ(m.squares().size(), 81u);
  }
  EXPECT_EQ(singles, 4);
  EXPECT_EQ(all.select(all.default_phase()).phase_name(), "rows-2-6-10-14");
}

TEST(PatternModel, FormatOneStillLoadsWithoutPhaseIndices) {
  auto j = nlohmann::json::parse(read_text(kIphone));
  j["format"] = "patterntrack-pattern/1";
  for (auto& d : j["lattice"]) d.erase("phase");
  nlohmann::json kept = nlohmann::json::array();
  for (const auto& p : j["phases"])
    if (p["name"] == j["default_phase"]) kept.push_back(p);
  j["phases"] = kept;
  const auto m = pt::PatternModel::from_json_text(j.dump(), "old.json");
  EXPECT_EQ(m.size(), 144u);
  EXPECT_TRUE(m.phase_indices().empty());
  for (const auto& d : m.dots()) EXPECT_EQ(d.phase, -1);
}

TEST(PatternModel, PhaseEntryMustHoldExactlyItsPhase) {
  auto err = error_after([](auto& j) { j["phases"][1]["lattice_ids"][0] = 0; });
  EXPECT_NE(err.find("is dot 0 of phase 0, not 1"), std::string::npos) << err;
  err = error_after([](auto& j) { j["lattice"][9].erase("phase"); });
  EXPECT_NE(err.find("lattice[9] has no \"phase\""), std::string::npos) << err;
  err = error_after([](auto& j) { j["default_phase"] = "rows-9"; });
  EXPECT_NE(err.find("is not a listed phase"), std::string::npos) << err;
}
