#include "lifter.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace pt::fw {

Lifter::Lifter(const CameraModel& camera, const LifterParams& params)
    : camera_(camera), params_(params) {
  if (params_.depth_window < 1 || params_.depth_window > 8) {
    throw std::invalid_argument("lifter: depth_window must be in 1..8");
  }
  if (params_.min_depth_samples < 3) {
    throw std::invalid_argument("lifter: min_depth_samples must be >= 3");
  }
  if (!(params_.edge_tolerance_m > 0) || !(params_.edge_tolerance_rel >= 0)) {
    throw std::invalid_argument("lifter: edge tolerances must be positive");
  }
  // Depth registered to the IR frame (the capture-folder contract) is the usual
  // grid: its rays are ready before the first frame, not built during it.
  rays_.prepare(camera_, camera_.width(), camera_.height());
}

bool Lifter::lift_plane(const Eigen::Vector3d& ray, const Plane& plane, Eigen::Vector3d* p) const {
  const double c = plane.n.dot(ray);
  if (std::abs(c) < params_.min_ray_cos) return false;
  const double s = plane.d / c;
  if (!(s > 0) || s > params_.max_range_m) return false;
  *p = s * ray;
  return true;
}

bool Lifter::fit_plane(const std::vector<Eigen::Vector3d>& pts, Plane* plane, double* rms) const {
  if (static_cast<int>(pts.size()) < params_.min_depth_samples) return false;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& q : pts) mean += q;
  mean /= static_cast<double>(pts.size());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const auto& q : pts) cov += (q - mean) * (q - mean).transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig;
  eig.computeDirect(cov);  // closed form for 3x3; the samples are centred
  if (eig.info() != Eigen::Success) return false;
  // Degenerate (collinear) samples: the two larger spreads must both exist.
  if (eig.eigenvalues()(1) <= 1e-12 * std::max(1.0, eig.eigenvalues()(2))) return false;
  plane->n = eig.eigenvectors().col(0);
  plane->d = plane->n.dot(mean);
  // Residual in depth along each sample's own ray (not the orthogonal
  // distance: a plane tilted along the line of sight fits both sides of a
  // depth step closely in 3D but not in depth).
  double se = 0;
  for (const auto& q : pts) {
    const Eigen::Vector3d r = q / q.z();  // (x, y, 1)
    const double c = plane->n.dot(r);
    if (std::abs(c) < 1e-9) return false;
    const double dz = q.z() - plane->d / c;
    se += dz * dz;
  }
  *rms = std::sqrt(se / static_cast<double>(pts.size()));
  return true;
}

uint8_t Lifter::lift_depth(const Eigen::Vector2d& pixel, const Eigen::Vector3d& ray,
                           const DepthMap& depth, Eigen::Vector3d* p) {
  const Eigen::Vector2d dp = depth_pixel(pixel, depth);
  const double du = dp.x(), dv = dp.y();
  const int x0 = static_cast<int>(std::floor(du)), y0 = static_cast<int>(std::floor(dv));
  if (x0 < 0 || y0 < 0 || x0 + 1 >= depth.width || y0 + 1 >= depth.height) return 0;
  const double fx = du - x0, fy = dv - y0;
  const double z00 = depth.at(x0, y0), z10 = depth.at(x0 + 1, y0);
  const double z01 = depth.at(x0, y0 + 1), z11 = depth.at(x0 + 1, y0 + 1);
  if (!(z00 > 0 && z10 > 0 && z01 > 0 && z11 > 0)) return 0;  // hole under the dot
  const double z_bilinear =
      (1 - fx) * (1 - fy) * z00 + fx * (1 - fy) * z10 + (1 - fx) * fy * z01 + fx * fy * z11;
  window_.clear();
  window_z_.clear();
  const Window w = window_around(dp, depth);
  for (int y = w.y0; y <= w.y1; ++y) {
    for (int x = w.x0; x <= w.x1; ++x) {
      const double zm = depth.at(x, y);
      if (!(zm > 0) || !std::isfinite(zm) || !rays_.valid(x, y)) continue;
      const Eigen::Vector2f& xy = rays_.at(x, y);
      window_.emplace_back(xy.x() * zm, xy.y() * zm, zm);
      window_z_.push_back(zm);
    }
  }
  const double tol = params_.edge_tolerance_m + params_.edge_tolerance_rel * z_bilinear;
  Plane plane;
  double rms = 0;
  uint8_t bits = kDotLifted | kDotFromDepth;
  if (!fit_plane(window_, &plane, &rms)) return 0;
  if (rms > tol / 2) {
    // A depth edge runs through the window: keep the side of the depth
    // pixel nearest the dot.
    const double z_near =
        depth.at(std::clamp(w.cx, 0, depth.width - 1), std::clamp(w.cy, 0, depth.height - 1));
    side_.clear();
    for (std::size_t i = 0; i < window_.size(); ++i) {
      if (std::abs(window_z_[i] - z_near) < tol) side_.push_back(window_[i]);
    }
    if (!fit_plane(side_, &plane, &rms) || rms > tol / 2) return 0;
    bits |= kDotDepthEdge;
  }
  if (!lift_plane(ray, plane, p)) return 0;
  return bits;
}

Eigen::Vector2d Lifter::depth_pixel(const Eigen::Vector2d& pixel, const DepthMap& depth) const {
  // Pixel centres at integers in both grids.
  const double sx = static_cast<double>(depth.width) / camera_.width();
  const double sy = static_cast<double>(depth.height) / camera_.height();
  return {(pixel.x() + 0.5) * sx - 0.5, (pixel.y() + 0.5) * sy - 0.5};
}

Lifter::Window Lifter::window_around(const Eigen::Vector2d& dp, const DepthMap& depth) const {
  const int r = params_.depth_window;
  Window w;
  w.cx = static_cast<int>(std::lround(dp.x()));
  w.cy = static_cast<int>(std::lround(dp.y()));
  w.x0 = std::max(w.cx - r, 0);
  w.x1 = std::min(w.cx + r, depth.width - 1);
  w.y0 = std::max(w.cy - r, 0);
  w.y1 = std::min(w.cy + r, depth.height - 1);
  return w;
}

void Lifter::prefetch_windows(const std::vector<Detection>& detections,
                              const DepthMap& depth) const {
  for (const Detection& det : detections) {
    const Window w = window_around(depth_pixel({det.u_px, det.v_px}, depth), depth);
    for (int y = w.y0; y <= w.y1 && w.x0 <= w.x1; ++y) {
      __builtin_prefetch(&depth.z_steps[static_cast<std::size_t>(y) * depth.width + w.x0]);
      __builtin_prefetch(&depth.z_steps[static_cast<std::size_t>(y) * depth.width + w.x1]);
      rays_.prefetch(w.x0, w.x1, y);
    }
  }
}

void Lifter::lift(const std::vector<Detection>& detections, const Surface& surface,
                  std::vector<Dot>* dots, uint16_t* frame_flags) {
  dots->clear();
  dots->reserve(detections.size());
  const bool have_depth =
      surface.depth && surface.depth->width > 1 && surface.depth->height > 1 &&
      surface.depth->z_steps.size() ==
          static_cast<std::size_t>(surface.depth->width) * surface.depth->height;
  if (!have_depth && !surface.plane) *frame_flags |= kFrameNoSurface;
  if (have_depth) {
    rays_.prepare(camera_, surface.depth->width, surface.depth->height);
    prefetch_windows(detections, *surface.depth);
  }
  int saturated = 0;
  for (const Detection& det : detections) {
    Dot dot;
    dot.u_px = static_cast<float>(det.u_px);
    dot.v_px = static_cast<float>(det.v_px);
    dot.intensity = static_cast<float>(det.intensity);
    dot.area_px = static_cast<uint16_t>(std::min(det.area_px, 65535));
    if (det.saturated) {
      dot.quality |= kDotSaturated;
      ++saturated;
    }
    if (det.border) dot.quality |= kDotImageBorder;
    Eigen::Vector3d ray;
    if (camera_.pixel_ray({det.u_px, det.v_px}, &ray)) {
      Eigen::Vector3d p;
      uint8_t bits = 0;
      if (have_depth) {
        bits = lift_depth({det.u_px, det.v_px}, ray, *surface.depth, &p);
        if (!bits) dot.quality |= kDotDepthEdge;  // hole or edge: depth unusable here
      }
      if (!bits && surface.plane && lift_plane(ray, *surface.plane, &p)) bits = kDotLifted;
      if (bits) {
        dot.quality |= bits;
        dot.point_m = {static_cast<float>(p.x()), static_cast<float>(p.y()),
                       static_cast<float>(p.z())};
      }
    }
    dots->push_back(dot);
  }
  if (!detections.empty() && saturated * 4 > static_cast<int>(detections.size())) {
    *frame_flags |= kFrameSaturated;
  }
}

}  // namespace pt::fw
