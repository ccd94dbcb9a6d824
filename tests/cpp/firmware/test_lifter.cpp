// Lifter: ray x plane and the depth-map path (local plane fit, holes, edges).
#include <gtest/gtest.h>

#include <tuple>

#include "lifter.h"

namespace pt::fw {
namespace {

const CameraModel kCam(640, 360, 500, 500, 319.5, 179.5, LensModel::kPinhole,
                       {-0.1, 0.02, 0.001, -0.001, 0});

Plane tilted_plane() {
  Plane p;
  p.n = Eigen::Vector3d(0.1, -0.6, -0.8);
  p.d = -0.9;
  std::string err;
  normalise_plane(&p, &err);
  return p;
}

// The pixel where a point on the plane images, and the point.
Detection det_at(const Eigen::Vector3d& p) {
  Eigen::Vector2d px;
  EXPECT_TRUE(kCam.project(p, &px));
  Detection d;
  d.u_px = px.x();
  d.v_px = px.y();
  d.area_px = 4;
  return d;
}

// Depth map of a plane (z per pixel, metres) on a w x h grid registered to the
// IR image, optionally a depth step of `jump_m` for x >= step_x.
std::shared_ptr<DepthMap> plane_depth(const Plane& plane, int step_x = 10000, double jump_m = 0,
                                      int w = 160, int h = 90) {
  auto map = std::make_shared<DepthMap>();
  map->width = w;  // default: a quarter of the IR resolution, as the phone's depth map
  map->height = h;
  map->step_m = 1.0f / 16384;  // 0.06 mm steps, 4 m range: well below the fit tolerances
  map->z_steps.resize(static_cast<std::size_t>(w) * h);
  const double sx = 640.0 / w, sy = 360.0 / h;  // IR pixels per depth pixel
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      Eigen::Vector2d xy;
      EXPECT_TRUE(kCam.undistort({(x + 0.5) * sx - 0.5, (y + 0.5) * sy - 0.5}, &xy));
      const Eigen::Vector3d ray(xy.x(), xy.y(), 1.0);
      const double s = plane.d / plane.n.dot(ray);
      map->z_steps[static_cast<std::size_t>(y) * w + x] =
          static_cast<uint16_t>(std::lround((s + (x >= step_x ? jump_m : 0.0)) / map->step_m));
    }
  }
  return map;
}

TEST(Lifter, PlaneIntersectionIsExact) {
  const Plane plane = tilted_plane();
  Lifter lifter(kCam);
  std::vector<Detection> dets;
  std::vector<Eigen::Vector3d> truth;
  for (double u : {-0.3, 0.0, 0.25}) {
    for (double v : {-0.1, 0.2}) {
      const Eigen::Vector3d r(u, v, 1.0);
      truth.push_back(r * (plane.d / plane.n.dot(r)));
      dets.push_back(det_at(truth.back()));
    }
  }
  Surface s;
  s.plane = plane;
  std::vector<Dot> dots;
  uint16_t flags = 0;
  lifter.lift(dets, s, &dots, &flags);
  ASSERT_EQ(dots.size(), dets.size());
  EXPECT_EQ(flags, 0);
  for (std::size_t i = 0; i < dots.size(); ++i) {
    EXPECT_EQ(dots[i].quality, kDotLifted);
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(dots[i].point_m[k], truth[i][k], 2e-6);
  }
}

TEST(Lifter, NoSurfaceAndGrazingRaysStayUnlifted) {
  Lifter lifter(kCam);
  std::vector<Dot> dots;
  uint16_t flags = 0;
  lifter.lift({det_at({0, 0, 1})}, Surface{}, &dots, &flags);
  EXPECT_TRUE(flags & kFrameNoSurface);
  EXPECT_FALSE(dots[0].quality & kDotLifted);
  Surface s;
  s.plane = Plane{Eigen::Vector3d(0, 0, 1), -1.0};  // behind the camera
  flags = 0;
  lifter.lift({det_at({0, 0, 1})}, s, &dots, &flags);
  EXPECT_FALSE(dots[0].quality & kDotLifted);
}

TEST(Lifter, DepthMapLocalPlaneFit) {
  const Plane plane = tilted_plane();
  Lifter lifter(kCam);
  Surface s;
  s.depth = plane_depth(plane);
  std::vector<Detection> dets;
  std::vector<Eigen::Vector3d> truth;
  for (double u : {-0.25, 0.05, 0.3}) {
    const Eigen::Vector3d r(u, 0.1, 1.0);
    truth.push_back(r * (plane.d / plane.n.dot(r)));
    dets.push_back(det_at(truth.back()));
  }
  std::vector<Dot> dots;
  uint16_t flags = 0;
  lifter.lift(dets, s, &dots, &flags);
  for (std::size_t i = 0; i < dots.size(); ++i) {
    EXPECT_EQ(dots[i].quality, kDotLifted | kDotFromDepth);
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(dots[i].point_m[k], truth[i][k], 1e-4);
  }
}

TEST(Lifter, DepthGridOfAnotherSizeIsBackProjectedAfresh) {
  // The lifter keeps the back-projection of the last depth grid; a grid of
  // another size (a phone that changes its depth resolution) must not reuse it.
  const Plane near_plane = tilted_plane();
  Plane far_plane = near_plane;
  far_plane.d *= 1.5;
  Lifter lifter(kCam);
  const Eigen::Vector3d r(0.2, -0.05, 1.0);
  for (const auto& [plane, w, h] :
       {std::tuple{near_plane, 160, 90}, std::tuple{far_plane, 320, 180},
        std::tuple{near_plane, 80, 45}, std::tuple{far_plane, 160, 90}}) {
    const Eigen::Vector3d p = r * (plane.d / plane.n.dot(r));
    Surface s;
    s.depth = plane_depth(plane, 10000, 0, w, h);
    std::vector<Dot> dots;
    uint16_t flags = 0;
    lifter.lift({det_at(p)}, s, &dots, &flags);
    ASSERT_EQ(dots[0].quality, kDotLifted | kDotFromDepth) << w << "x" << h;
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(dots[0].point_m[k], p[k], 1e-4) << w << "x" << h;
  }
}

TEST(Lifter, DepthHolesFallBackToThePlaneAndEdgesAreFlagged) {
  const Plane plane = tilted_plane();
  Lifter lifter(kCam);
  const Eigen::Vector3d r(0.0, 0.1, 1.0);
  const Eigen::Vector3d p = r * (plane.d / plane.n.dot(r));
  const Detection d = det_at(p);
  // Hole under the dot.
  auto holed = plane_depth(plane);
  const int cx = static_cast<int>(std::floor((d.u_px + 0.5) / 4 - 0.5));
  const int cy = static_cast<int>(std::floor((d.v_px + 0.5) / 4 - 0.5));
  for (int y = cy - 1; y <= cy + 2; ++y) {
    for (int x = cx - 1; x <= cx + 2; ++x) holed->z_steps[y * 160 + x] = 0;
  }
  Surface s;
  s.depth = holed;
  std::vector<Dot> dots;
  uint16_t flags = 0;
  lifter.lift({d}, s, &dots, &flags);
  EXPECT_EQ(dots[0].quality, kDotDepthEdge);  // hole, no plane: not lifted
  s.plane = plane;
  lifter.lift({d}, s, &dots, &flags);
  EXPECT_EQ(dots[0].quality, kDotDepthEdge | kDotLifted);  // from the plane
  // A 20 cm depth step just right of the dot: lifted on the dot's side, flagged.
  Surface e;
  e.depth = plane_depth(plane, cx + 1, 0.2);
  lifter.lift({d}, e, &dots, &flags);
  EXPECT_EQ(dots[0].quality, kDotLifted | kDotFromDepth | kDotDepthEdge);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(dots[0].point_m[k], p[k], 2e-3);
}

}  // namespace
}  // namespace pt::fw
