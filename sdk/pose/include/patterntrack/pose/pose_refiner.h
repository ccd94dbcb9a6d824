// PoseRefiner: Levenberg-Marquardt on ray angles with a Huber loss, with
// re-matching of every observed dot to its nearest model dot between rounds.
//
// Input: observed points (viewer frame, metres), an initial T_projector_viewer
// (x_projector = R x_viewer + t). The residual of a point matched to model dot
// j is the angle between the point's bearing from the projector centre and ray
// j, as a 2-vector in the tangent plane of ray j (radians).
// Each residual is whitened by the measurement noise of its 3D point carried
// into the projector's tangent plane: the viewer's depth noise lies along the
// viewer ray (sigma = depth_sigma_const + depth_sigma_rel * range), its pixel
// noise across it (pixel_sigma_rad * range). Depth noise thus only blurs
// residuals along the epipolar direction; across it they stay sharp, which is
// what separates the near-180-degree roll twin and minigrid shifts.
// Output: the refined pose, the match of every point (model dot id or -1), the
// inlier count, the inlier RMS angle (radians) and `cost`: the mean over ALL
// points of min(m, cost_clip)^2 with m the whitened distance (in sigmas) to the
// matched model dot; unmatched points count cost_clip^2. The cost compares
// hypotheses fairly: dots a hypothesis does not explain count fully.
// `inlier_cost` is the same mean over the matched points only: near 2 (a chi^2 of
// two degrees of freedom) for the true pose, 8-14 for a wrong pose that lands
// many dots within the match radius by chance; it scales with the noise model.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "patterntrack/pose/pattern_index.h"
#include "patterntrack/pose/rigid.h"

namespace pt::pose {

struct RefineOptions {
  int rounds = 2;                      // match + LM rounds
  int iterations = 6;                  // LM iterations per round
  double match_tolerance_first = 0.4;  // pitch units, first round
  double match_tolerance = 0.3;        // pitch units, later rounds and the final match
  double huber = 2.0;                  // sigmas (whitened residual)
  double cost_clip = 4.0;              // sigmas
  // Measurement noise of the observed points (viewer frame; the viewer is at the origin).
  double pixel_sigma_rad = 0.3 / 635.0;  // across the viewer ray, radians
  double depth_sigma_const = 0.003;      // along the viewer ray, metres
  double depth_sigma_rel = 0.004;        // ... plus this share of the range
  double floor_sigma_rad = 2e-4;         // projector-side floor (model error), radians
};

struct RefineResult {
  Rigid T_projector_viewer;
  std::vector<int> match;  // per point: model dot id or -1
  int inliers = 0;
  double rms = 0.0;          // radians, over inliers
  double cost = 0.0;         // pitch^2, see above
  double inlier_cost = 0.0;  // sigma^2 per matched point, see above
  bool ok = false;           // false when fewer than 4 points matched
};

// Matches every point to its nearest model dot within `tolerance` (pitch units).
// Returns the number matched; d2 (optional) gets squared distances in pitch^2
// (unmatched: +inf).
int match_points(const PatternIndex& index, const Eigen::Matrix3Xd& points,
                 const Rigid& T_projector_viewer, double tolerance, std::vector<int>& match,
                 std::vector<double>* d2 = nullptr);

// LM over the given matches only (match[i] < 0 skipped) with the noise model and
// Huber threshold (sigmas) of `opt`; returns the pose.
Rigid lm_refine(const PatternIndex& index, const Eigen::Matrix3Xd& points,
                const std::vector<int>& match, const Rigid& T_projector_viewer, int iterations,
                const RefineOptions& opt);

// Huber cost (sigmas^2, summed over matched points) after one Gauss-Newton step
// from T on the given matches, as the quadratic model predicts it: c - g^T H^-1 g / 2.
// Screens many relabellings for the price of one linearisation each.
double gauss_newton_cost(const PatternIndex& index, const Eigen::Matrix3Xd& points,
                         const std::vector<int>& match, const Rigid& T_projector_viewer,
                         const RefineOptions& opt);

// Squared whitened residual (sigmas^2) of point p matched to model dot id.
double whitened_sq(const PatternIndex& index, const Eigen::Vector3d& p, int id,
                   const Rigid& T_projector_viewer, const RefineOptions& opt);

RefineResult refine_pose(const PatternIndex& index, const Eigen::Matrix3Xd& points,
                         const Rigid& T_projector_viewer, const RefineOptions& opt = {});

// The roll twin of a refined result (index.has_twin() must hold): its matches
// relabelled through index.twin_dot(), LM from twin() * T on those, then
// refine_pose. ok = false when the twin explains fewer than 4 dots.
RefineResult refine_twin(const PatternIndex& index, const Eigen::Matrix3Xd& points,
                         const RefineResult& r, const RefineOptions& opt = {});

}  // namespace pt::pose
