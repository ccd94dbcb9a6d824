// PatternIndex: fast nearest-model-dot queries in the projector's pattern plane.
//
// Every model ray r (projector frame, unit) is placed on the projector's
// gnomonic plane g = (r.x / r.z, r.y / r.z) (dimensionless, tangent of the
// angle). A uniform grid hash with cells of half the smallest dot spacing holds
// at most one dot per cell, so a query inspects 3 x 3 cells.
//
// `pitch` is the median nearest-neighbour spacing of the dots on that plane; the
// estimator states all its matching tolerances in pitch units. The index also
// keeps, per dot, an orthonormal tangent basis of its ray (for angular
// residuals) and the symmetry classes of the unit squares: squares at the same
// place inside their minigrid are one class, represented by the member whose
// centre is closest to the pattern axis.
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
  // Dot dc columns and dr rows away from dot id in the pattern-wide lattice
  // (minigrids side by side), or -1: the relabelling of a lattice shift.
  int shifted_dot(int id, int dc, int dr) const {
    const int c = gcol_[id] + dc - col0_, r = grow_[id] + dr - row0_;
    if (c < 0 || r < 0 || c >= lattice_w_ || r >= lattice_h_) return -1;
    return lattice_[static_cast<std::size_t>(r) * lattice_w_ + c];
  }
  // Dot nearest to twin() * ray(id) (the label a dot takes in the twin), or -1.
  int twin_dot(int id) const { return twin_map_[id]; }

 private:
  // Sets twin_, has_twin_ and twin_map_ (see above); needs rays_, the grid and pitch_.
  void find_twin();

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
  std::vector<int> gcol_, grow_;  // pattern-wide column and row of each dot
  // Dense lattice: dot id at (column - col0_, row - row0_), -1 where there is none.
  std::vector<int> lattice_;
  int col0_ = 0, row0_ = 0, lattice_w_ = 0, lattice_h_ = 0;
};

}  // namespace pt::pose
