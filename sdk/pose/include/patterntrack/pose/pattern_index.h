// PatternIndex: fast nearest-model-dot queries in the projector's pattern plane.
//
// Every model ray r (projector frame, unit) is placed on the projector's
// gnomonic plane g = (r.x / r.z, r.y / r.z) (dimensionless, tangent of the
// angle). A uniform grid hash with cells of half the smallest dot spacing holds
// at most one dot per cell, so a query inspects 3 x 3 cells.
//
// `pitch` is the median nearest-neighbour spacing on that plane of the dots of
// one emission phase (a model of several phases, e.g. the whole lattice, keeps
// the pitch of its phases: ~1 column, while its dots sit ~0.6 pitch apart); the
// estimator states all its matching tolerances in pitch units, and a match
// radius never exceeds half the smallest spacing of the model's dots. The index also
// keeps, per dot, an orthonormal tangent basis of its ray (for angular
// residuals) and the symmetry classes of the unit squares: squares at the same
// place inside their minigrid are one class, represented by the member whose
// centre is closest to the pattern axis.
//
// Phase shifts (models of several emission phases): one phase is the next moved
// by a rows of the lattice. phase_shifts() are those moves as rotations Q of the
// emitter frame (one per row shift and row parity, as staggered rows shift by
// half a column either way), fitted to the dots that stay inside their minigrid;
// a pose T_projector_viewer relabelled by Q * T explains the frame shifted by
// `rows` phases, exactly inside the minigrids and off by a gap across them.
//
// Roll twin: when the pattern rolled by 180 degrees about the emitter axis,
// then turned by a small rotation, lands on its own dots (the iPhone phase
// does: rolled, it sits 0.3 pitch beside most dots, and a turn of 0.75 pitch
// lands every dot within 0.1 pitch), twin() is that rotation M of the emitter
// frame and twin_dot() the label each dot takes: a pose T_projector_viewer and
// M * T_projector_viewer explain a frame almost equally.
#pragma once

#include <Eigen/Core>
#include <array>
#include <vector>

#include "patterntrack/pattern_model.h"

namespace pt::pose {

struct PhaseShift {
  int rows = 0;  // lattice rows the labels move by (the phase index moves by as much)
  Eigen::Matrix3d Q = Eigen::Matrix3d::Identity();
  std::vector<int> dot;  // rotated_dot(Q, id) of every dot id: the label it moves to, or -1
};

class PatternIndex {
 public:
  // Throws std::invalid_argument for models with fewer than 4 dots or rays
  // not in front of the emitter (z <= 0.05).
  explicit PatternIndex(const PatternModel& model);

  // Nearest dot to the gnomonic point g within `radius` (gnomonic units, at most
  // 0.5 * min_spacing()); returns its id or -1, and its squared distance in d2.
  int nearest(const Eigen::Vector2d& g, double radius, double& d2) const {
    const double fx = (g.x() - x0_) * inv_cell_, fy = (g.y() - y0_) * inv_cell_;
    if (!(fx >= 1.0 && fy >= 1.0 && fx < nx_ - 1 && fy < ny_ - 1)) return -1;
    const int cx = static_cast<int>(fx), cy = static_cast<int>(fy);
    int best = -1;
    double bd = radius * radius;
    for (int yy = cy - 1; yy <= cy + 1; ++yy) {
      const int* row = &cells_[static_cast<std::size_t>(yy) * nx_];
      for (int xx = cx - 1; xx <= cx + 1; ++xx) {
        const int id = row[xx];
        if (id < 0) continue;
        const double d = (g - gnomonic_[id]).squaredNorm();
        if (d < bd) {
          bd = d;
          best = id;
        }
      }
    }
    d2 = bd;
    return best;
  }

  std::size_t size() const { return rays_.size(); }
  double pitch() const { return pitch_; }
  double min_spacing() const { return min_spacing_; }
  const Eigen::Vector3d& ray(int id) const { return rays_[id]; }
  const Eigen::Vector2d& gnomonic(int id) const { return gnomonic_[id]; }
  // Rows are two orthonormal tangent directions of ray(id).
  const Eigen::Matrix<double, 2, 3>& tangent(int id) const { return tangent_[id]; }
  const std::vector<std::array<int, 4>>& squares() const { return squares_; }
  // For each square class: the representative square index, then all members.
  const std::vector<std::vector<int>>& square_classes() const { return classes_; }
  bool has_twin() const { return has_twin_; }
  const Eigen::Matrix3d& twin() const { return twin_; }
  // Dot dc columns and dr phase rows (row_step() lattice rows each) away from dot
  // id in the pattern-wide lattice (minigrids side by side), or -1: the
  // relabelling of a lattice shift that keeps every dot's emission phase.
  int shifted_dot(int id, int dc, int dr) const { return lattice_dot(id, dc, dr * row_step_); }
  // Dot `rows` lattice rows away in the same column (its phase moves by `rows`), or
  // -1: the relabelling of an absolute-phase shift.
  int phase_shifted_dot(int id, int rows) const { return lattice_dot(id, 0, rows); }
  // Lattice rows between successive rows of one phase (4 for the iPhone).
  int row_step() const { return row_step_; }
  // Emission phase index of dot id (-1: the model does not say) and the sorted
  // indices present.
  int phase(int id) const { return phase_[id]; }
  const std::vector<int>& phases() const { return phases_; }
  const std::vector<PhaseShift>& phase_shifts() const { return phase_shifts_; }
  // Dot nearest to Q * ray(id) within half the smallest spacing, or -1.
  int rotated_dot(const Eigen::Matrix3d& Q, int id) const {
    const Eigen::Vector3d r = Q * rays_[id];
    if (!(r.z() > 0.0)) return -1;
    double d2 = 0.0;
    return nearest(Eigen::Vector2d(r.x() / r.z(), r.y() / r.z()), 0.5 * min_spacing_, d2);
  }
  // Dot nearest to twin() * ray(id) (the label a dot takes in the twin), or -1.
  int twin_dot(int id) const { return twin_map_[id]; }

 private:
  // Sets twin_, has_twin_ and twin_map_ (see above); needs rays_, the grid and pitch_.
  void find_twin();
  // Sets phase_shifts_ (see above); needs the lattice coordinates.
  void find_phase_shifts(const PatternModel& model);

  std::vector<Eigen::Vector3d> rays_;
  std::vector<Eigen::Vector2d> gnomonic_;
  std::vector<Eigen::Matrix<double, 2, 3>> tangent_;
  std::vector<std::array<int, 4>> squares_;
  std::vector<std::vector<int>> classes_;
  std::vector<int> cells_;
  double x0_ = 0, y0_ = 0, inv_cell_ = 1;
  int nx_ = 0, ny_ = 0;
  double pitch_ = 0, min_spacing_ = 0;
  bool has_twin_ = false;
  Eigen::Matrix3d twin_ = Eigen::Matrix3d::Identity();
  std::vector<int> twin_map_;
  int lattice_dot(int id, int dc, int drows) const {
    const int c = gcol_[id] + dc - col0_, r = grow_[id] + drows - row0_;
    if (c < 0 || r < 0 || c >= lattice_w_ || r >= lattice_h_) return -1;
    return lattice_[static_cast<std::size_t>(r) * lattice_w_ + c];
  }

  std::vector<int> phase_, phases_;
  std::vector<PhaseShift> phase_shifts_;
  std::vector<int> gcol_, grow_;  // pattern-wide column and lattice row of each dot
  int row_step_ = 1;
  // Dense lattice: dot id at (column - col0_, row - row0_), -1 where there is none.
  std::vector<int> lattice_;
  int col0_ = 0, row0_ = 0, lattice_w_ = 0, lattice_h_ = 0;
};

}  // namespace pt::pose
