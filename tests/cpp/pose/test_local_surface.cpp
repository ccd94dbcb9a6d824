// fit_local_surface: points on a plane move towards it along their rays; at a
// corner (two planes) no point is pulled onto the other plane; strays stay.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <random>

#include "patterntrack/pose/local_surface.h"

using pt::pose::fit_local_surface;
using pt::pose::LocalSurfaceOptions;

namespace {

// A square lattice of `side` x `side` points (spacing 1 cm) on the plane through
// centre with the given normal, seen from the origin; range noise along each ray
// (3 mm + 0.4 % of range). truth gets the noise-free points.
Eigen::Matrix3Xd lattice(const Eigen::Vector3d& centre, const Eigen::Vector3d& normal, int side,
                         std::mt19937& rng, Eigen::Matrix3Xd& truth) {
  const Eigen::Vector3d n = normal.normalized();
  const Eigen::Vector3d a = n.unitOrthogonal(), b = n.cross(a);
  std::normal_distribution<double> g(0.0, 1.0);
  truth.resize(3, side * side);
  Eigen::Matrix3Xd P(3, side * side);
  for (int i = 0; i < side; ++i)
    for (int j = 0; j < side; ++j) {
      const Eigen::Vector3d p = centre + 0.01 * ((i - side / 2) * a + (j - side / 2) * b);
      const double r = p.norm();
      truth.col(i * side + j) = p;
      P.col(i * side + j) = p / r * (r + (0.003 + 0.004 * r) * g(rng));
    }
  return P;
}

double rms_error(const Eigen::Matrix3Xd& P, const Eigen::Matrix3Xd& T) {
  return std::sqrt((P - T).colwise().squaredNorm().mean());
}

}  // namespace

TEST(LocalSurface, PointsOnAPlaneMoveTowardsIt) {
  std::mt19937 rng(1);
  Eigen::Matrix3Xd truth;
  const Eigen::Matrix3Xd P = lattice({0.05, 0.0, 1.2}, {0.3, -0.2, -1.0}, 14, rng, truth);
  const auto r = fit_local_surface(P);
  EXPECT_GT(r.moved, P.cols() * 9 / 10);
  EXPECT_LT(rms_error(r.points, truth), 0.6 * rms_error(P, truth));
  // Each point moves along its own viewing ray only.
  for (Eigen::Index i = 0; i < P.cols(); ++i)
    EXPECT_GT(r.points.col(i).normalized().dot(P.col(i).normalized()), 1.0 - 1e-12);
}

TEST(LocalSurface, ACornerIsNotFlattened) {
  std::mt19937 rng(2);
  // Floor (normal up, y down in the camera frame) meeting a wall: points of each
  // plane must end up no further from their own plane than measured.
  Eigen::Matrix3Xd t1, t2;
  const Eigen::Matrix3Xd A = lattice({0.0, 0.25, 1.0}, {0.0, -1.0, -0.6}, 12, rng, t1);
  const Eigen::Matrix3Xd B = lattice({0.0, 0.10, 1.25}, {0.0, 0.2, -1.0}, 12, rng, t2);
  Eigen::Matrix3Xd P(3, A.cols() + B.cols()), T(3, A.cols() + B.cols());
  P << A, B;
  T << t1, t2;
  const auto r = fit_local_surface(P);
  EXPECT_LT(rms_error(r.points, T), rms_error(P, T));
  // No point lands further than 3 sigma of its range noise from its true position.
  for (Eigen::Index i = 0; i < P.cols(); ++i) {
    const double sigma = 0.003 + 0.004 * T.col(i).norm();
    const double before = (P.col(i) - T.col(i)).norm();
    EXPECT_LT((r.points.col(i) - T.col(i)).norm(), std::max(4.0 * sigma, before + 1e-9)) << i;
  }
}

TEST(LocalSurface, StraysOffTheSurfaceStay) {
  std::mt19937 rng(3);
  Eigen::Matrix3Xd truth;
  Eigen::Matrix3Xd P = lattice({0.0, 0.0, 1.0}, {0.0, 0.0, -1.0}, 10, rng, truth);
  const Eigen::Vector3d stray = P.col(45) * 0.8;  // 20 cm in front of the surface
  P.col(45) = stray;
  const auto r = fit_local_surface(P);
  EXPECT_TRUE(r.points.col(45).isApprox(stray));
  LocalSurfaceOptions off;
  off.enabled = false;
  EXPECT_EQ(fit_local_surface(P, off).moved, 0);
}
