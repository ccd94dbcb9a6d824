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

constexpr const char* kFormat1 = "patterntrack-pattern/1";
constexpr const char* kFormat2 = "patterntrack-pattern/2";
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

PatternDot parse_dot(const Checker& c, const json& j, std::size_t index, bool with_phase) {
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
  if (with_phase) {
    d.phase = c.integer(c.field(j, "phase", where), where + ".phase");
    c.require(d.phase >= 0, where + ".phase is negative");
  }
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

// One entry of "phases": its name, (format 2) emission phase index, dots and squares.
PatternPhase parse_phase(const Checker& c, const json& p, std::size_t i,
                         const std::vector<PatternDot>& lattice, bool format2) {
  const std::string at = "phases[" + std::to_string(i) + "]";
  PatternPhase ph;
  const json& name = c.field(p, "name", at);
  c.require(name.is_string() && !name.get<std::string>().empty(), at + ".name is not a string");
  ph.name = name.get<std::string>();
  const std::string where = "phase \"" + ph.name + "\"";
  if (format2) {
    const json& index = c.field(p, "index", where);
    if (!index.is_null()) {
      ph.index = c.integer(index, where + ".index");
      c.require(ph.index >= 0, where + ".index is negative");
    }
  }

  const json& ids = c.field(p, "lattice_ids", where);
  c.require(ids.is_array() && !ids.empty(), where + ".lattice_ids is not a non-empty array");
  std::set<int> used;
  std::vector<PatternDot> dots;
  for (std::size_t k = 0; k < ids.size(); ++k) {
    const std::string iw = where + ".lattice_ids[" + std::to_string(k) + "]";
    const int id = c.integer(ids[k], iw);
    c.require(id >= 0 && id < static_cast<int>(lattice.size()), iw + " is outside the lattice");
    c.require(used.insert(id).second, where + ".lattice_ids repeats dot " + std::to_string(id));
    c.require(ph.index < 0 || lattice[id].phase == ph.index,
              iw + " is dot " + std::to_string(id) + " of phase " +
                  std::to_string(lattice[id].phase) + ", not " + std::to_string(ph.index));
    ph.lattice_ids.push_back(id);
    dots.push_back(lattice[id]);
  }
  if (ph.index >= 0)
    for (const PatternDot& d : lattice)
      c.require(
          d.phase != ph.index || used.count(d.lattice_id) == 1,
          where + ".lattice_ids leaves out dot " + std::to_string(d.lattice_id) + " of its phase");

  const json& squares = c.field(p, "squares", where);
  c.require(squares.is_array(), where + ".squares is not an array");
  std::set<std::array<int, 4>> unique_squares;
  for (std::size_t k = 0; k < squares.size(); ++k) {
    const std::string sw = where + ".squares[" + std::to_string(k) + "]";
    c.require(squares[k].is_array() && squares[k].size() == 4, sw + " does not have 4 corners");
    std::array<int, 4> s{};
    for (int q = 0; q < 4; ++q) {
      s[q] = c.integer(squares[k][q], sw);
      c.require(s[q] >= 0 && s[q] < static_cast<int>(dots.size()),
                sw + " names a dot outside the phase");
    }
    check_square(c, dots, s, sw);
    std::array<int, 4> key = s;
    std::sort(key.begin(), key.end());
    c.require(unique_squares.insert(key).second, sw + " repeats another square");
    ph.squares.push_back(s);
  }
  return ph;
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
  c.require(format.is_string() &&
                (format.get<std::string>() == kFormat1 || format.get<std::string>() == kFormat2),
            std::string("format is not \"") + kFormat2 + "\" (or \"" + kFormat1 + "\")");
  const bool format2 = format.get<std::string>() == kFormat2;

  PatternModel m;
  m.format_ = format.get<std::string>();
  const json& name = c.field(root, "name", "file");
  c.require(name.is_string() && !name.get<std::string>().empty(), "name is not a string");
  m.name_ = name.get<std::string>();

  const json& lattice = c.field(root, "lattice", "file");
  c.require(lattice.is_array() && !lattice.empty(), "lattice is not a non-empty array");
  for (std::size_t i = 0; i < lattice.size(); ++i)
    m.lattice_.push_back(parse_dot(c, lattice[i], i, format2));
  check_no_duplicates(c, m.lattice_);

  const json& phases = c.field(root, "phases", "file");
  c.require(phases.is_array() && !phases.empty(), "phases is not a non-empty array");
  std::set<std::string> names;
  std::set<int> indices;
  for (std::size_t i = 0; i < phases.size(); ++i) {
    PatternPhase ph = parse_phase(c, phases[i], i, m.lattice_, format2);
    c.require(names.insert(ph.name).second, "phases repeat the name \"" + ph.name + "\"");
    c.require(ph.index < 0 || indices.insert(ph.index).second,
              "phases repeat the index " + std::to_string(ph.index));
    m.phases_.push_back(std::move(ph));
  }
  if (format2) {
    // Every dot's phase is listed, as one complete selection of that index.
    std::set<int> dot_phases;
    for (const PatternDot& d : m.lattice_) dot_phases.insert(d.phase);
    for (const int k : dot_phases)
      c.require(indices.count(k) == 1,
                "lattice dots of phase " + std::to_string(k) + " have no phase entry");
    m.lattice_phase_indices_.assign(dot_phases.begin(), dot_phases.end());
  }
  const json& def = c.field(root, "default_phase", "file");
  c.require(def.is_string(), "default_phase is not a string");
  m.default_phase_ = def.get<std::string>();
  c.require(names.count(m.default_phase_) == 1,
            "default_phase \"" + m.default_phase_ + "\" is not a listed phase");
  m.origin_ = origin;
  return m.select(phase.empty() ? m.default_phase_ : phase);
}

PatternModel PatternModel::select(const std::string& phase) const {
  const PatternPhase* selected = nullptr;
  for (const PatternPhase& p : phases_)
    if (p.name == phase) selected = &p;
  if (selected == nullptr) {
    std::string listed;
    for (const PatternPhase& p : phases_) listed += (listed.empty() ? "" : ", ") + p.name;
    throw PatternModelError("pattern file " + origin_ + ": has no phase named \"" + phase +
                            "\" (phases: " + listed + ")");
  }
  PatternModel m = *this;
  m.phase_name_ = selected->name;
  m.squares_ = selected->squares;
  m.dots_.clear();
  std::set<int> present;
  for (const int id : selected->lattice_ids) {
    m.dots_.push_back(lattice_[id]);
    if (lattice_[id].phase >= 0) present.insert(lattice_[id].phase);
  }
  m.phase_indices_.assign(present.begin(), present.end());
  m.rays_.resize(3, static_cast<Eigen::Index>(m.dots_.size()));
  for (std::size_t i = 0; i < m.dots_.size(); ++i)
    m.rays_.col(static_cast<Eigen::Index>(i)) = m.dots_[i].ray;
  return m;
}

}  // namespace pt
