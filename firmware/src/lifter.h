// Lifter: turns detected dot pixels into 3D points on the surface.
//
// Input: detections (pixels), the IR camera's CameraModel, and a Surface: the
// phone's depth map registered to the IR image, and/or a plane, both in the
// IR camera frame. Output: pt::Dot with point_m in the IR camera frame
// (metres) and DotQuality bits.
//
// Depth map: the depth pixels in a (2 * depth_window + 1)^2 window around the
// dot are back-projected with the camera model and a plane is fitted to
// them (least squares); the dot's ray is intersected with that local plane.
// Holes (too few valid pixels, or a missing pixel among the four bilinear
// neighbours) and depth edges (fit residual in depth above edge_tolerance) are
// rejected: on an edge only the pixels on the dot's side (depth within the
// tolerance of the depth pixel nearest the dot) are refitted and the dot is
// flagged kDotDepthEdge; when that fails too, or at a hole, the plane is used
// if there is one, else the dot stays unlifted.
// Plane: ray x plane; rays parallel to the plane or hitting it behind the
// camera leave the dot unlifted.
#pragma once

#include <vector>

#include "depth_rays.h"
#include "detector.h"
#include "patterntrack/camera_model.h"
#include "patterntrack/dot_frame.h"
#include "surface.h"

namespace pt::fw {

struct LifterParams {
  int depth_window = 2;              // half-size of the depth window, depth pixels
  int min_depth_samples = 6;         // fewer valid pixels in the window: a hole
  double edge_tolerance_m = 0.01;    // absolute part of the edge tolerance, metres
  double edge_tolerance_rel = 0.02;  // plus this fraction of the depth
  double min_ray_cos = 0.05;         // |n . ray| below this: grazing, not lifted
  double max_range_m = 20.0;         // farther intersections are rejected
};

class Lifter {
 public:
  Lifter(const CameraModel& camera, const LifterParams& params = {});
  const CameraModel& camera() const { return camera_; }

  // Fills dots (one per detection, same order). *frame_flags gets
  // kFrameNoSurface when there is no surface at all, kFrameSaturated when more
  // than a quarter of the dots are saturated.
  void lift(const std::vector<Detection>& detections, const Surface& surface,
            std::vector<Dot>* dots, uint16_t* frame_flags);

 private:
  bool lift_plane(const Eigen::Vector3d& ray, const Plane& plane, Eigen::Vector3d* p) const;
  // 0: not lifted, else DotQuality bits to add.
  uint8_t lift_depth(const Eigen::Vector2d& pixel, const Eigen::Vector3d& ray,
                     const DepthMap& depth, Eigen::Vector3d* p);
  // IR pixel -> depth-map pixel coordinates (surface.h).
  Eigen::Vector2d depth_pixel(const Eigen::Vector2d& pixel, const DepthMap& depth) const;
  // The depth window around depth-map point dp: its centre pixel and its bounds
  // clipped to the map (empty, x0 > x1 or y0 > y1, when dp lies far outside).
  struct Window {
    int cx, cy, x0, x1, y0, y1;
  };
  Window window_around(const Eigen::Vector2d& dp, const DepthMap& depth) const;
  // Asks the memory system for every dot's depth window (and its rays) at once: a
  // frame's depth map is new memory, and fetched one window at a time its cache
  // misses would not overlap.
  void prefetch_windows(const std::vector<Detection>& detections, const DepthMap& depth) const;
  bool fit_plane(const std::vector<Eigen::Vector3d>& pts, Plane* plane, double* rms) const;

  CameraModel camera_;
  LifterParams params_;
  DepthRays rays_;  // of the current depth grid (built for the IR frame's own size at first)
  // Per-dot scratch, kept to save allocations: window points (IR camera frame,
  // metres), their depths, and the points on the dot's side of an edge.
  std::vector<Eigen::Vector3d> window_, side_;
  std::vector<double> window_z_;
};

}  // namespace pt::fw
