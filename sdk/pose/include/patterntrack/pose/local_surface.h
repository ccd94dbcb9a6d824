// LocalSurface: each observed point moved along its viewing ray onto the
// surface its neighbours describe.
//
// A module lifts each dot by its own depth lookup: its range carries
// independent noise (sigma = a + b * range) along the viewer ray, ten times its
// error across it. The dots of one pattern lie on a surface that is planar over
// a few dots (walls, tables, floors; not across a corner or a table edge). Per
// point: its nearest neighbours in the viewer's image (up to `neighbours`
// within `radius_spacings` of the typical spacing), a plane fitted to them in
// inverse range (a plane n.x = c through rays u holds 1/r = (n / c).u exactly,
// linear in n / c, with each 1/r weighted by its noise sigma / r^2), refitted
// without the neighbours more than `reject_sigmas` off it. Where the fit holds
// (enough neighbours left, their chi^2 per degree of freedom at most `max_chi2`,
// the point itself within reject_sigmas) the point takes the plane's range
// along its own ray; elsewhere (corners, edges, strays, flying pixels) it stays
// as measured. Local by construction: no plane for the whole frame.
//
// Frame: viewer camera, metres; the viewer is at the origin.
#pragma once

#include <Eigen/Core>

namespace pt::pose {

struct LocalSurfaceOptions {
  bool enabled = true;
  int neighbours = 8;                // nearest neighbours fitted per point
  int min_neighbours = 5;            // ... at least this many must remain after rejection
  double radius_spacings = 2.5;      // neighbours within this many typical spacings
  double reject_sigmas = 3.0;        // neighbours (and the point) off the plane by more
  double max_chi2 = 2.5;             // fit quality: chi^2 per degree of freedom
  double depth_sigma_const = 0.003;  // range noise model of the points, metres ...
  double depth_sigma_rel = 0.004;    // ... plus this share of the range
};

struct LocalSurfaceResult {
  Eigen::Matrix3Xd points;  // moved (or kept) points, same order
  int moved = 0;            // points moved onto their local plane
};

LocalSurfaceResult fit_local_surface(const Eigen::Matrix3Xd& points,
                                     const LocalSurfaceOptions& opt = {});

}  // namespace pt::pose
