#include "depth_rays.h"

#include <limits>

namespace pt::fw {

void DepthRays::prepare(const CameraModel& camera, int depth_width, int depth_height) {
  if (depth_width == width_ && depth_height == height_) return;
  width_ = depth_width;
  height_ = depth_height;
  const std::size_t n = static_cast<std::size_t>(width_) * height_;
  xy_.assign(n, Eigen::Vector2f::Constant(std::numeric_limits<float>::quiet_NaN()));
  const double sx = static_cast<double>(width_) / camera.width();
  const double sy = static_cast<double>(height_) / camera.height();
  for (int y = 0; y < height_; ++y) {
    for (int x = 0; x < width_; ++x) {
      Eigen::Vector2d xy;
      if (!camera.undistort({(x + 0.5) / sx - 0.5, (y + 0.5) / sy - 0.5}, &xy)) continue;
      xy_[index(x, y)] = xy.cast<float>();
    }
  }
}

}  // namespace pt::fw
