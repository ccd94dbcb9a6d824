#include "patterntrack/pattern_model.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <tuple>

namespace pt {
namespace {

using nlohmann::json;

constexpr const char* kFormat = "patterntrack-pattern/1";
constexpr double kUnitTolerance = 1e-9;     // |ray| - 1
constexpr double kMinSeparationRad = 1e-6;  // two dots closer than this are duplicates

class Checker {
 public:
  explicit Checker(std::string origin) : origin_(std::move(origin)) {}

  [[noreturn]] void fail(const std::string& what) const {
    throw PatternModelError("pattern file " + origin_ + ": " + what);
  }
  void require(bool ok, const std::string& what) const {
    if (!ok) fail(what);
  }
  const json& field(const json& obj, const char* key, const std::string& where) const {
    require(obj.is_object(), where + " is not an object");
    auto it = obj.find(key);
    require(it != obj.end(), where + " has no \"" + key + "\"");
    return *it;
  }
  int integer(const json& v, const std::string& where) const {
    require(v.is_number_integer(), where + " is not an integer");
    return v.get<int>();
  }
  double number(const json& v, const std::string& where) const {
    require(v.is_number(), where + " is not a number");
    const double x = v.get<double>();
    require(std::isfinite(x), where + " is not finite");
    return x;
  }
  template <int N>
  Eigen::Matrix<double, N, 1> vector(const json& v, const std::string& where) const {
    require(v.is_array() && v.size() == N, where + " is not an array of " + std::to_string(N));
    Eigen::Matrix<double, N, 1> out;
    for (int i = 0; i < N; ++i) out[i] = number(v[i], where + "[" + std::to_string(i) + "]");
    return out;
  }

 private:
  std::string origin_;
};

PatternDot parse_dot(const Checker& c, const json& j, std::size_t index) {
  const std::string where = "lattice[" + std::to_string(index) + "]";
  PatternDot d;
  d.lattice_id = c.integer(c.field(j, "id", where), where + ".id");
  c.require(d.lattice_id == static_cast<int>(index),
            where + ".id is " + std::to_string(d.lattice_id) + ", expected its index");
  const Eigen::Vector2d mg = c.vector<2>(c.field(j, "minigrid", where), where + ".minigrid");
  d.minigrid_x = static_cast<int>(mg.x());
  d.minigrid_y = static_cast<int>(mg.y());
  c.require(mg.x() == d.minigrid_x && mg.y() == d.minigrid_y, where + ".minigrid is not integer");
  d.row = c.integer(c.field(j, "row", where), where + ".row");
  d.col = c.integer(c.field(j, "col", where), where + ".col");
  d.plane = c.vector<2>(c.field(j, "plane", where), where + ".plane");
  d.ray = c.vector<3>(c.field(j, "ray", where), where + ".ray");
  c.require(std::abs(d.ray.norm() - 1.0) < kUnitTolerance, where + ".ray is not a unit vector");
  c.require(d.ray.z() > 0.0, where + ".ray does not point forward (z <= 0)");
  return d;
}

void check_no_duplicates(const Checker& c, const std::vector<PatternDot>& dots) {
  std::set<std::tuple<int, int, int, int>> seen;
  for (const auto& d : dots) {
    const bool fresh = seen.insert({d.minigrid_x, d.minigrid_y, d.row, d.col}).second;
    c.require(fresh, "lattice[" + std::to_string(d.lattice_id) +
                         "] repeats another dot's "
                         "minigrid, row and column");
  }
  const double min_cos = std::cos(kMinSeparationRad);
  for (std::size_t i = 0; i < dots.size(); ++i)
    for (std::size_t k = i + 1; k < dots.size(); ++k)
      c.require(dots[i].ray.dot(dots[k].ray) < min_cos, "lattice[" + std::to_string(i) +
                                                            "] and lattice[" + std::to_string(k) +
                                                            "] have the same ray");
}

// A square's corners are TL, TR, BR, BL of one minigrid: TL/TR and BL/BR share a
// row, TL/BL and TR/BR share a column, TR is right of TL and BL below TL.
void check_square(const Checker& c, const std::vector<PatternDot>& dots,
                  const std::array<int, 4>& s, const std::string& where) {
  const PatternDot &tl = dots[s[0]], &tr = dots[s[1]], &br = dots[s[2]], &bl = dots[s[3]];
  for (const PatternDot* d : {&tr, &br, &bl})
    c.require(d->minigrid_x == tl.minigrid_x && d->minigrid_y == tl.minigrid_y,
              where + " spans two minigrids");
  c.require(tl.row == tr.row && bl.row == br.row && tl.col == bl.col && tr.col == br.col,
            where + " corners are not on two rows and two columns");
  c.require(tr.col == tl.col + 1 && bl.row > tl.row,
            where + " corners are not adjacent in the winding TL, TR, BR, BL");
}

}  // namespace

PatternModel PatternModel::from_file(const std::string& path, const std::string& phase) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw PatternModelError("pattern file " + path + ": cannot be opened");
  std::ostringstream text;
  text << in.rdbuf();
  return from_json_text(text.str(), path, phase);
}

PatternModel PatternModel::from_json_text(const std::string& text, const std::string& origin,
                                          const std::string& phase) {
  const Checker c(origin);
  json root;
  try {
    root = json::parse(text);
  } catch (const json::parse_error& e) {
    c.fail(std::string("is not valid JSON (truncated?): ") + e.what());
  }
  const json& format = c.field(root, "format", "file");
  c.require(format.is_string() && (format.get<std::string>() == kFormat ||
                                   format.get<std::string>() == "patterntrack-pattern/2"),
            std::string("format is not \"") + kFormat + "\"");

  PatternModel m;
  const json& name = c.field(root, "name", "file");
  c.require(name.is_string() && !name.get<std::string>().empty(), "name is not a string");
  m.name_ = name.get<std::string>();

  const json& lattice = c.field(root, "lattice", "file");
  c.require(lattice.is_array() && !lattice.empty(), "lattice is not a non-empty array");
  for (std::size_t i = 0; i < lattice.size(); ++i)
    m.lattice_.push_back(parse_dot(c, lattice[i], i));
  check_no_duplicates(c, m.lattice_);

  const json& phases = c.field(root, "phases", "file");
  c.require(phases.is_array() && !phases.empty(), "phases is not a non-empty array");
  std::string wanted = phase;
  if (wanted.empty()) {
    const json& def = c.field(root, "default_phase", "file");
    c.require(def.is_string(), "default_phase is not a string");
    wanted = def.get<std::string>();
  }
  const json* selected = nullptr;
  for (const json& p : phases)
    if (p.is_object() && p.value("name", std::string()) == wanted) selected = &p;
  c.require(selected != nullptr, "has no phase named \"" + wanted + "\"");
  m.phase_name_ = wanted;
  const std::string where = "phase \"" + wanted + "\"";

  const json& ids = c.field(*selected, "lattice_ids", where);
  c.require(ids.is_array() && !ids.empty(), where + ".lattice_ids is not a non-empty array");
  std::set<int> used;
  for (std::size_t i = 0; i < ids.size(); ++i) {
    const int id = c.integer(ids[i], where + ".lattice_ids[" + std::to_string(i) + "]");
    c.require(id >= 0 && id < static_cast<int>(m.lattice_.size()),
              where + ".lattice_ids[" + std::to_string(i) + "] is outside the lattice");
    c.require(used.insert(id).second, where + ".lattice_ids repeats dot " + std::to_string(id));
    m.dots_.push_back(m.lattice_[id]);
  }

  const json& squares = c.field(*selected, "squares", where);
  c.require(squares.is_array(), where + ".squares is not an array");
  std::set<std::array<int, 4>> unique_squares;
  for (std::size_t i = 0; i < squares.size(); ++i) {
    const std::string sw = where + ".squares[" + std::to_string(i) + "]";
    c.require(squares[i].is_array() && squares[i].size() == 4, sw + " does not have 4 corners");
    std::array<int, 4> s{};
    for (int k = 0; k < 4; ++k) {
      s[k] = c.integer(squares[i][k], sw);
      c.require(s[k] >= 0 && s[k] < static_cast<int>(m.dots_.size()),
                sw + " names a dot outside the phase");
    }
    check_square(c, m.dots_, s, sw);
    std::array<int, 4> key = s;
    std::sort(key.begin(), key.end());
    c.require(unique_squares.insert(key).second, sw + " repeats another square");
    m.squares_.push_back(s);
  }

  m.rays_.resize(3, static_cast<Eigen::Index>(m.dots_.size()));
  for (std::size_t i = 0; i < m.dots_.size(); ++i)
    m.rays_.col(static_cast<Eigen::Index>(i)) = m.dots_[i].ray;
  return m;
}

}  // namespace pt
