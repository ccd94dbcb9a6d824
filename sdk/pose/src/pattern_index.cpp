#include "patterntrack/pose/pattern_index.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <stdexcept>

#include "patterntrack/pose/rigid.h"

namespace pt::pose {

PatternIndex::PatternIndex(const PatternModel& model) {
  const std::size_t n = model.size();
  if (n < 4) throw std::invalid_argument("PatternIndex: the model needs at least 4 dots");
  rays_.reserve(n);
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d r = model.dots()[i].ray.normalized();
    if (!(r.z() > 0.05))
      throw std::invalid_argument("PatternIndex: model ray " + std::to_string(i) +
                                  " is not in front of the emitter");
    rays_.push_back(r);
    gnomonic_.emplace_back(r.x() / r.z(), r.y() / r.z());
    // Tangent basis: e1 orthogonal to r in the x-z plane, e2 = r x e1.
    const Eigen::Vector3d e1 = Eigen::Vector3d(r.z(), 0.0, -r.x()).normalized();
    const Eigen::Vector3d e2 = r.cross(e1);
    Eigen::Matrix<double, 2, 3> B;
    B.row(0) = e1.transpose();
    B.row(1) = e2.transpose();
    tangent_.push_back(B);
  }
  for (const PatternDot& d : model.dots()) phase_.push_back(d.phase);
  phases_ = model.phase_indices();
  // Nearest neighbours over all dots (min_spacing) and within each dot's phase (pitch).
  std::vector<double> nn(n, std::numeric_limits<double>::infinity()), nn_phase = nn;
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = 0; j < n; ++j) {
      if (i == j) continue;
      const double d = (gnomonic_[i] - gnomonic_[j]).norm();
      nn[i] = std::min(nn[i], d);
      if (phase_[i] == phase_[j]) nn_phase[i] = std::min(nn_phase[i], d);
    }
  min_spacing_ = *std::min_element(nn.begin(), nn.end());
  if (!(min_spacing_ > 1e-6)) throw std::invalid_argument("PatternIndex: coincident model dots");
  std::vector<double> sorted = nn_phase;
  std::nth_element(sorted.begin(), sorted.begin() + n / 2, sorted.end());
  pitch_ = sorted[n / 2];

  // Grid hash: cell = min_spacing / 2 keeps one dot per cell; one empty cell of margin.
  const double cell = 0.5 * min_spacing_;
  inv_cell_ = 1.0 / cell;
  double xmin = 1e300, ymin = 1e300, xmax = -1e300, ymax = -1e300;
  for (const auto& g : gnomonic_) {
    xmin = std::min(xmin, g.x());
    ymin = std::min(ymin, g.y());
    xmax = std::max(xmax, g.x());
    ymax = std::max(ymax, g.y());
  }
  x0_ = xmin - 2.0 * cell;
  y0_ = ymin - 2.0 * cell;
  nx_ = static_cast<int>((xmax - x0_) * inv_cell_) + 3;
  ny_ = static_cast<int>((ymax - y0_) * inv_cell_) + 3;
  cells_.assign(static_cast<std::size_t>(nx_) * ny_, -1);
  for (std::size_t i = 0; i < n; ++i) {
    const int cx = static_cast<int>((gnomonic_[i].x() - x0_) * inv_cell_);
    const int cy = static_cast<int>((gnomonic_[i].y() - y0_) * inv_cell_);
    int& c = cells_[static_cast<std::size_t>(cy) * nx_ + cx];
    if (c >= 0) throw std::logic_error("PatternIndex: two dots in one grid cell");
    c = static_cast<int>(i);
  }

  find_twin();
  if (!has_twin_) twin_map_.assign(n, -1);

  // Pattern-wide lattice coordinates: minigrids side by side, in the lattice's own
  // rows and columns (so a row shift is a phase shift); row_step is the spacing of
  // successive rows of one phase among the selected dots.
  {
    int rows = 1, cols = 1;
    for (const PatternDot& d : model.lattice()) {
      rows = std::max(rows, d.row + 1);
      cols = std::max(cols, d.col + 1);
    }
    for (const PatternDot& d : model.dots()) {
      gcol_.push_back(cols * d.minigrid_x + d.col);
      grow_.push_back(rows * d.minigrid_y + d.row);
    }
    int step = 0;
    for (std::size_t i = 0; i < n; ++i)
      for (std::size_t j = 0; j < n; ++j)
        if (phase_[i] == phase_[j] && gcol_[i] == gcol_[j] && grow_[j] > grow_[i])
          step = step == 0 ? grow_[j] - grow_[i] : std::min(step, grow_[j] - grow_[i]);
    row_step_ = std::max(1, step);
    col0_ = *std::min_element(gcol_.begin(), gcol_.end());
    row0_ = *std::min_element(grow_.begin(), grow_.end());
    lattice_w_ = *std::max_element(gcol_.begin(), gcol_.end()) - col0_ + 1;
    lattice_h_ = *std::max_element(grow_.begin(), grow_.end()) - row0_ + 1;
    lattice_.assign(static_cast<std::size_t>(lattice_w_) * lattice_h_, -1);
    for (std::size_t i = 0; i < n; ++i) {
      int& place =
          lattice_[static_cast<std::size_t>(grow_[i] - row0_) * lattice_w_ + (gcol_[i] - col0_)];
      if (place >= 0) throw std::invalid_argument("PatternIndex: two dots at one lattice place");
      place = static_cast<int>(i);
    }
  }

  find_phase_shifts(model);

  // Square classes: same (row, col) of the top-left corner inside its minigrid.
  squares_ = model.squares();
  std::map<std::pair<int, int>, std::vector<int>> by_place;
  for (std::size_t s = 0; s < squares_.size(); ++s) {
    const PatternDot& tl = model.dots()[squares_[s][0]];
    by_place[{tl.row, tl.col}].push_back(static_cast<int>(s));
  }
  for (auto& [place, members] : by_place) {
    (void)place;
    int rep = members.front();
    double best = 1e300;
    for (int s : members) {
      Eigen::Vector3d c = Eigen::Vector3d::Zero();
      for (int k = 0; k < 4; ++k) c += rays_[squares_[s][k]];
      const double off = std::hypot(c.x() / c.z(), c.y() / c.z());
      if (off < best) {
        best = off;
        rep = s;
      }
    }
    std::vector<int> cls{rep};
    cls.insert(cls.end(), members.begin(), members.end());
    classes_.push_back(std::move(cls));
  }
}

void PatternIndex::find_phase_shifts(const PatternModel& model) {
  const int count = static_cast<int>(phases_.size());
  if (count < 2) return;
  const std::size_t n = rays_.size();
  for (int a = -(count - 1); a <= count - 1; ++a) {
    if (a == 0) continue;
    for (int parity = 0; parity < 2; ++parity) {
      Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
      int pairs = 0;
      for (std::size_t i = 0; i < n; ++i) {
        const PatternDot& d = model.dots()[i];
        if (d.row % 2 != parity) continue;
        const int j = phase_shifted_dot(static_cast<int>(i), a);
        if (j < 0 || model.dots()[j].minigrid_y != d.minigrid_y) continue;  // across a gap
        C += rays_[j] * rays_[i].transpose();
        ++pairs;
      }
      if (pairs < 3) continue;
      const Eigen::Matrix3d Q = kabsch_rotation(C);
      bool known = false;  // rows of one parity shift like the other (a even): one entry
      for (const PhaseShift& p : phase_shifts_)
        known = known || (p.rows == a && rotation_angle_between(p.Q, Q) < 0.1 * pitch_);
      if (known) continue;
      std::vector<int> moved(n);
      for (std::size_t i = 0; i < n; ++i) moved[i] = rotated_dot(Q, static_cast<int>(i));
      phase_shifts_.push_back({a, Q, std::move(moved)});
    }
  }
}

void PatternIndex::find_twin() {
  // The rolled pattern R r_i (R = roll by 180 degrees) is moved by a small rotation
  // S onto the dots. Candidates for S take the rolled dot nearest the axis onto each
  // dot within two pitches of it; the candidate that lands the most rolled dots
  // within 0.2 pitch of a dot wins and is refined by Kabsch over those pairs. A
  // per-dot nearest-offset median would pick the wrong S whenever a shift that
  // suits most columns leaves the minigrid edges in the gaps (the iPhone phase:
  // -0.3 pitch fits 3 of 4 columns, +0.75 pitch fits every dot).
  const std::size_t n = rays_.size();
  const Eigen::Matrix3d roll = Eigen::Vector3d(-1.0, -1.0, 1.0).asDiagonal();
  const double tol2 = std::pow(0.2 * pitch_, 2);
  auto mapped = [&](const Eigen::Matrix3d& M, std::vector<int>& map) {
    map.assign(n, -1);
    int count = 0;
    for (std::size_t i = 0; i < n; ++i) {
      const Eigen::Vector3d r = M * rays_[i];
      if (!(r.z() > 0.0)) continue;
      double d2 = 0.0;
      const int j = nearest(Eigen::Vector2d(r.x() / r.z(), r.y() / r.z()), 0.5 * min_spacing_, d2);
      if (j >= 0 && (r - rays_[j]).squaredNorm() <= tol2) {  // chord ~ angle, radians
        map[i] = j;
        ++count;
      }
    }
    return count;
  };
  std::size_t axis = 0;
  for (std::size_t i = 1; i < n; ++i)
    if (rays_[i].z() > rays_[axis].z()) axis = i;
  const Eigen::Vector3d a = roll * rays_[axis];
  Eigen::Matrix3d best_M = Eigen::Matrix3d::Identity();
  int best_count = -1;
  std::vector<int> map;
  for (std::size_t j = 0; j < n; ++j) {
    if (std::acos(std::clamp(a.dot(rays_[j]), -1.0, 1.0)) > 2.0 * pitch_) continue;
    const Eigen::Matrix3d S = Eigen::Quaterniond::FromTwoVectors(a, rays_[j]).toRotationMatrix();
    const int count = mapped(S * roll, map);
    if (count > best_count) {
      best_count = count;
      best_M = S * roll;
    }
  }
  if (best_count < 0 || static_cast<std::size_t>(best_count) * 10 < n * 9) return;
  // Kabsch: the rotation taking every rolled dot onto its partner, then the final map.
  for (int pass = 0; pass < 2; ++pass) {
    mapped(best_M, map);
    Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
    for (std::size_t i = 0; i < n; ++i)
      if (map[i] >= 0) C += rays_[map[i]] * rays_[i].transpose();
    best_M = kabsch_rotation(C);
  }
  twin_ = best_M;
  has_twin_ = true;
  twin_map_.assign(n, -1);
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d r = twin_ * rays_[i];
    if (!(r.z() > 0.0)) continue;
    double d2 = 0.0;
    twin_map_[i] = nearest(Eigen::Vector2d(r.x() / r.z(), r.y() / r.z()), 0.5 * min_spacing_, d2);
  }
}

}  // namespace pt::pose
