#include "patterntrack/pose/local_surface.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <vector>

namespace pt::pose {
namespace {

// Bearings bucketed in a uniform grid over the image plane (x / z, y / z).
class BearingGrid {
 public:
  BearingGrid(const std::vector<Eigen::Vector2d>& g, const std::vector<char>& valid) : g_(g) {
    Eigen::Vector2d lo(1e300, 1e300), hi(-1e300, -1e300);
    int n = 0;
    for (std::size_t i = 0; i < g.size(); ++i)
      if (valid[i]) {
        lo = lo.cwiseMin(g[i]);
        hi = hi.cwiseMax(g[i]);
        ++n;
      }
    lo_ = lo;
    const Eigen::Vector2d ext = (hi - lo).cwiseMax(1e-9);
    // Cells of about the mean spacing if the dots filled their bounding box.
    cell_ = std::max(std::sqrt(ext.x() * ext.y() / std::max(1, n)), 1e-6);
    nx_ = static_cast<int>(ext.x() / cell_) + 1;
    ny_ = static_cast<int>(ext.y() / cell_) + 1;
    while (static_cast<double>(nx_) * ny_ > 4.0 * n + 16) {
      cell_ *= 1.5;
      nx_ = static_cast<int>(ext.x() / cell_) + 1;
      ny_ = static_cast<int>(ext.y() / cell_) + 1;
    }
    start_.assign(static_cast<std::size_t>(nx_) * ny_ + 1, 0);
    std::vector<int> cell_of(g.size(), -1);
    for (std::size_t i = 0; i < g.size(); ++i)
      if (valid[i]) ++start_[(cell_of[i] = cell_index(g[i])) + 1];
    for (std::size_t c = 1; c < start_.size(); ++c) start_[c] += start_[c - 1];
    items_.resize(n);
    std::vector<int> fill(start_.begin(), start_.end() - 1);
    for (std::size_t i = 0; i < g.size(); ++i)
      if (cell_of[i] >= 0) items_[fill[cell_of[i]]++] = static_cast<int>(i);
  }

  double cell() const { return cell_; }

  // Calls f(j, squared distance) for every point within `radius` of point i (j != i).
  template <class F>
  void near(int i, double radius, F&& f) const {
    const int r = static_cast<int>(std::ceil(radius / cell_));
    const int cx = cx_of(g_[i]), cy = cy_of(g_[i]);
    const double r2 = radius * radius;
    for (int y = std::max(0, cy - r); y <= std::min(ny_ - 1, cy + r); ++y)
      for (int x = std::max(0, cx - r); x <= std::min(nx_ - 1, cx + r); ++x) {
        const int c = y * nx_ + x;
        for (int k = start_[c]; k < start_[c + 1]; ++k) {
          const int j = items_[k];
          if (j == i) continue;
          const double d2 = (g_[j] - g_[i]).squaredNorm();
          if (d2 <= r2) f(j, d2);
        }
      }
  }

 private:
  int cx_of(const Eigen::Vector2d& p) const {
    return std::clamp(static_cast<int>((p.x() - lo_.x()) / cell_), 0, nx_ - 1);
  }
  int cy_of(const Eigen::Vector2d& p) const {
    return std::clamp(static_cast<int>((p.y() - lo_.y()) / cell_), 0, ny_ - 1);
  }
  int cell_index(const Eigen::Vector2d& p) const { return cy_of(p) * nx_ + cx_of(p); }

  const std::vector<Eigen::Vector2d>& g_;
  Eigen::Vector2d lo_;
  double cell_ = 1.0;
  int nx_ = 1, ny_ = 1;
  std::vector<int> start_, items_;
};

}  // namespace

LocalSurfaceResult fit_local_surface(const Eigen::Matrix3Xd& P, const LocalSurfaceOptions& opt) {
  LocalSurfaceResult out;
  out.points = P;
  const int n = static_cast<int>(P.cols());
  if (!opt.enabled || n < opt.min_neighbours + 1) return out;
  std::vector<Eigen::Vector2d> g(n);
  std::vector<Eigen::Vector3d> u(n);
  std::vector<double> inv_r(n), sigma(n);  // 1 / range and its noise sigma
  std::vector<char> valid(n, 0);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d p = P.col(i);
    const double r = p.norm();
    if (!(p.z() > 1e-6) || !(r > 0.0)) continue;
    valid[i] = 1;
    g[i] = Eigen::Vector2d(p.x() / p.z(), p.y() / p.z());
    u[i] = p / r;
    inv_r[i] = 1.0 / r;
    sigma[i] = (opt.depth_sigma_const + opt.depth_sigma_rel * r) / (r * r);
  }
  const BearingGrid grid(g, valid);
  // Typical spacing: the median distance of a point to its nearest neighbour.
  std::vector<double> nn;
  nn.reserve(n);
  for (int i = 0; i < n; ++i) {
    if (!valid[i]) continue;
    double best = 1e300;
    grid.near(i, 3.0 * grid.cell(), [&](int, double d2) { best = std::min(best, d2); });
    if (best < 1e300) nn.push_back(std::sqrt(best));
  }
  if (static_cast<int>(nn.size()) < opt.min_neighbours + 1) return out;
  std::nth_element(nn.begin(), nn.begin() + nn.size() / 2, nn.end());
  const double radius = opt.radius_spacings * nn[nn.size() / 2];

  std::vector<std::pair<double, int>> cand;
  std::vector<int> use, kept;
  Eigen::LDLT<Eigen::Matrix3d> ldlt;
  for (int i = 0; i < n; ++i) {
    if (!valid[i]) continue;
    cand.clear();
    grid.near(i, radius, [&](int j, double d2) { cand.push_back({d2, j}); });
    if (static_cast<int>(cand.size()) < opt.min_neighbours) continue;
    const std::size_t k = std::min<std::size_t>(cand.size(), opt.neighbours);
    std::partial_sort(cand.begin(), cand.begin() + k, cand.end());
    use.clear();
    for (std::size_t a = 0; a < k; ++a) use.push_back(cand[a].second);
    // Plane a.u = 1/r by weighted least squares; twice, the second time without the
    // neighbours the first fit puts more than reject_sigmas off.
    Eigen::Vector3d a = Eigen::Vector3d::Zero();
    Eigen::Matrix3d A;
    bool fitted = false;
    for (int pass = 0; pass < 2; ++pass) {
      A.setZero();
      Eigen::Vector3d b = Eigen::Vector3d::Zero();
      for (const int j : use) {
        const double w = 1.0 / (sigma[j] * sigma[j]);
        A.noalias() += w * u[j] * u[j].transpose();
        b += w * inv_r[j] * u[j];
      }
      ldlt.compute(A);
      if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().minCoeff() > 0.0)) break;
      a = ldlt.solve(b);
      fitted = a.allFinite();
      if (!fitted || pass == 1) break;
      kept.clear();
      for (const int j : use)
        if (std::abs(inv_r[j] - a.dot(u[j])) <= opt.reject_sigmas * sigma[j]) kept.push_back(j);
      if (static_cast<int>(kept.size()) < opt.min_neighbours) {
        fitted = false;
        break;
      }
      use.swap(kept);
    }
    if (!fitted) continue;
    double chi2 = 0.0;
    for (const int j : use) chi2 += std::pow((inv_r[j] - a.dot(u[j])) / sigma[j], 2);
    const int dof = static_cast<int>(use.size()) - 3;
    if (dof < 2 || chi2 > opt.max_chi2 * dof) continue;
    // The plane's prediction of this point's 1/r and its variance u^T A^-1 u, combined
    // with the point's own measurement by inverse variance.
    const double pred = a.dot(u[i]);
    const double var_pred = u[i].dot(ldlt.solve(u[i]));  // ldlt holds the last fit's A
    const double var_self = sigma[i] * sigma[i];
    if (!(pred > 0.0) || !(var_pred > 0.0) ||
        std::abs(inv_r[i] - pred) > opt.reject_sigmas * std::sqrt(var_self + var_pred))
      continue;
    const double y = (inv_r[i] / var_self + pred / var_pred) / (1.0 / var_self + 1.0 / var_pred);
    out.points.col(i) = u[i] / y;
    ++out.moved;
  }
  return out;
}

}  // namespace pt::pose
