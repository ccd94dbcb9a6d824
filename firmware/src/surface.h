// Surface models the lifter intersects dot rays with.
//
// Plane: points X with n . X = d in the IR camera frame (n unit, d metres).
// DepthMap: z depth per cell in fixed steps of step_m metres, 0 = no depth, on
// a pixel grid registered to the IR image (same field of view; it may be coarser,
// pixel centres map by (u + 0.5) * w_depth / w_ir - 0.5). 16-bit steps, as the
// sources carry depth (capture folders in mm, the wire in 1/4096 m): a decoded
// frame's depth takes half the memory of floats.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace pt::fw {

struct Plane {
  Eigen::Vector3d n = Eigen::Vector3d::UnitZ();
  double d = 1.0;
};

struct DepthMap {
  int width = 0;
  int height = 0;
  float step_m = 1e-3f;           // metres per step of z_steps
  std::vector<uint16_t> z_steps;  // row-major, 0 = no depth
  // z at cell (x, y), metres (0 = no depth).
  float at(int x, int y) const {
    return step_m * static_cast<float>(z_steps[static_cast<std::size_t>(y) * width + x]);
  }
};

// What the lifter may use for one frame; depth wins over the plane.
struct Surface {
  std::optional<Plane> plane;
  std::shared_ptr<const DepthMap> depth;
};

// Normalises n and checks finiteness; false (and *error set) on a bad plane.
bool normalise_plane(Plane* plane, std::string* error);

}  // namespace pt::fw
