// DepthRays: the IR camera's normalised coordinates of every depth-pixel centre.
//
// A depth map registered to the IR image (surface.h) may be coarser than it:
// depth pixel (x, y) has its centre at IR pixel ((x + 0.5) / sx - 0.5,
// (y + 0.5) / sy - 0.5) with sx = w_depth / w_ir, sy = h_depth / h_ir. Its
// back-projection at depth z is z * (x_n, y_n, 1), where (x_n, y_n) are the
// undistorted normalised coordinates (X/Z, Y/Z) of that IR pixel. Undistorting
// is iterative, so the lifter takes them from this table, built once per
// depth-grid size (the camera does not change while the daemon runs).
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <vector>

#include "patterntrack/camera_model.h"

namespace pt::fw {

class DepthRays {
 public:
  // Rebuilds the table when the grid size differs from the last one.
  void prepare(const CameraModel& camera, int depth_width, int depth_height);

  // Normalised undistorted (X/Z, Y/Z) of depth pixel (x, y); valid(x, y) false
  // (and at() NaN) where the camera model cannot undistort it (outside its domain).
  const Eigen::Vector2f& at(int x, int y) const { return xy_[index(x, y)]; }
  bool valid(int x, int y) const { return std::isfinite(xy_[index(x, y)].x()); }
  // Cache hint for the entries of row y, columns x0..x1 (about to be read).
  void prefetch(int x0, int x1, int y) const {
    __builtin_prefetch(&xy_[index(x0, y)]);
    __builtin_prefetch(&xy_[index(x1, y)]);
  }

 private:
  std::size_t index(int x, int y) const { return static_cast<std::size_t>(y) * width_ + x; }

  int width_ = 0, height_ = 0;
  std::vector<Eigen::Vector2f> xy_;  // NaN where not undistortable
};

}  // namespace pt::fw
