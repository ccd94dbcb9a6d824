#include "patterntrack/pose/pose_refiner.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>

namespace pt::pose {

int match_points(const PatternIndex& index, const Eigen::Matrix3Xd& points, const Rigid& T,
                 double tolerance, std::vector<int>& match, std::vector<double>* d2out) {
  const int n = static_cast<int>(points.cols());
  match.assign(n, -1);
  if (d2out) d2out->assign(n, std::numeric_limits<double>::infinity());
  const double radius = std::min(tolerance * index.pitch(), 0.5 * index.min_spacing());
  const double inv_p2 = 1.0 / (index.pitch() * index.pitch());
  int count = 0;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d q = T.R * points.col(i) + T.t;
    if (!(q.z() > 0.0)) continue;
    double d2 = 0.0;
    const int id = index.nearest(Eigen::Vector2d(q.x() / q.z(), q.y() / q.z()), radius, d2);
    if (id < 0) continue;
    match[i] = id;
    if (d2out) (*d2out)[i] = d2 * inv_p2;
    ++count;
  }
  return count;
}

namespace {

// Residual e (2), its Jacobian J (2 x 6) w.r.t. [omega, dt] and the whitening
// W = inverse(noise covariance of e) for point p matched to dot id.
struct Lin {
  Eigen::Vector2d e;
  Eigen::Matrix<double, 2, 6> J;
  Eigen::Matrix2d W;
  bool ok = false;
};

Lin linearise_point(const PatternIndex& index, const Eigen::Vector3d& p, int id, const Rigid& T,
                    const RefineOptions& opt, bool jacobian) {
  Lin l;
  const Eigen::Vector3d q = T.R * p + T.t;
  const double qn = q.norm();
  const double r = p.norm();
  if (!(qn > 0.0) || !(r > 0.0)) return l;
  const Eigen::Vector3d b = q / qn;
  const Eigen::Matrix<double, 2, 3>& B = index.tangent(id);
  l.e = B * b;  // tangent components of the bearing, ~ angle vector (radians)
  // de/dq = B (I - b b^T) / |q|
  const Eigen::Matrix<double, 2, 3> dq = (B - l.e * b.transpose()) / qn;
  // Noise of p: sl^2 I + (sd^2 - sl^2) u u^T, carried through de/dp = dq R.
  const double sl = opt.pixel_sigma_rad * r;
  const double sd = opt.depth_sigma_const + opt.depth_sigma_rel * r;
  const Eigen::Vector2d ju = dq * ((q - T.t) / r);  // R p / |p|
  // dq dq^T = (I - e e^T) / |q|^2, as B B^T = I and B b = e.
  const Eigen::Matrix2d dqdq = (Eigen::Matrix2d::Identity() - l.e * l.e.transpose()) / (qn * qn);
  Eigen::Matrix2d C = sl * sl * dqdq + (sd * sd - sl * sl) * (ju * ju.transpose());
  C.diagonal().array() += opt.floor_sigma_rad * opt.floor_sigma_rad;
  l.W = C.inverse();
  if (jacobian) {
    // dq/d[omega, dt] = [-[q]x, I] (left perturbation q' = exp(omega) q + dt).
    l.J.col(0) = dq.col(2) * q.y() - dq.col(1) * q.z();
    l.J.col(1) = dq.col(0) * q.z() - dq.col(2) * q.x();
    l.J.col(2) = dq.col(1) * q.x() - dq.col(0) * q.y();
    l.J.rightCols<3>() = dq;
  }
  l.ok = l.W.allFinite();
  return l;
}

// Huber cost on whitened residuals and the normal equations (H, g) at pose T.
double linearise(const PatternIndex& index, const Eigen::Matrix3Xd& points,
                 const std::vector<int>& match, const Rigid& T, const RefineOptions& opt,
                 Eigen::Matrix<double, 6, 6>* H, Eigen::Matrix<double, 6, 1>* g) {
  double cost = 0.0;
  if (H) H->setZero();
  if (g) g->setZero();
  const double k = opt.huber;
  for (int i = 0; i < static_cast<int>(match.size()); ++i) {
    if (match[i] < 0) continue;
    const Lin l = linearise_point(index, points.col(i), match[i], T, opt, H != nullptr);
    if (!l.ok) continue;
    const double m = std::sqrt(std::max(0.0, l.e.dot(l.W * l.e)));
    const double w = m <= k ? 1.0 : k / m;
    cost += m <= k ? 0.5 * m * m : k * (m - 0.5 * k);
    if (!H) continue;
    const Eigen::Matrix<double, 6, 2> JtW = l.J.transpose() * l.W;
    H->noalias() += w * JtW * l.J;
    g->noalias() += w * JtW * l.e;
  }
  return cost;
}

}  // namespace

double gauss_newton_cost(const PatternIndex& index, const Eigen::Matrix3Xd& points,
                         const std::vector<int>& match, const Rigid& T, const RefineOptions& opt) {
  Eigen::Matrix<double, 6, 6> H;
  Eigen::Matrix<double, 6, 1> g;
  const double c = linearise(index, points, match, T, opt, &H, &g);
  H.diagonal().array() += 1e-9 * (H.diagonal().array() + 1e-12);
  const double drop = 0.5 * g.dot(H.ldlt().solve(g));
  return std::isfinite(drop) ? std::max(0.0, c - drop) : c;
}

double whitened_sq(const PatternIndex& index, const Eigen::Vector3d& p, int id, const Rigid& T,
                   const RefineOptions& opt) {
  const Lin l = linearise_point(index, p, id, T, opt, false);
  if (!l.ok) return std::numeric_limits<double>::infinity();
  return l.e.dot(l.W * l.e);
}

Rigid lm_refine(const PatternIndex& index, const Eigen::Matrix3Xd& points,
                const std::vector<int>& match, const Rigid& T0, int iterations,
                const RefineOptions& opt) {
  Rigid T = T0;
  double lambda = 1e-4;
  Eigen::Matrix<double, 6, 6> H, Hn;
  Eigen::Matrix<double, 6, 1> g, gn;
  double cost = linearise(index, points, match, T, opt, &H, &g);
  for (int it = 0; it < iterations; ++it) {
    bool improved = false;
    for (int tries = 0; tries < 6 && !improved; ++tries) {
      Eigen::Matrix<double, 6, 6> A = H;
      A.diagonal() += lambda * (H.diagonal().array() + 1e-12).matrix();
      const Eigen::Matrix<double, 6, 1> d = -A.ldlt().solve(g);
      if (!d.allFinite()) return T;
      const Eigen::Matrix3d dR = so3_exp(d.head<3>());
      const Rigid Tn{dR * T.R, dR * T.t + d.tail<3>()};
      // The trial is linearised in full: most steps are accepted, and then H and g are ready.
      const double cn = linearise(index, points, match, Tn, opt, &Hn, &gn);
      if (cn <= cost) {
        // Converged: a relative decrease below 1e-6 moves the pose by far less than its noise.
        const bool converged = cost - cn <= 1e-6 * cost || d.norm() < 1e-10;
        T = Tn;
        lambda = std::max(lambda * 0.3, 1e-9);
        cost = cn;
        H = Hn;
        g = gn;
        improved = true;
        if (converged) return T;
      } else {
        lambda *= 10.0;
      }
    }
    if (!improved) break;
  }
  return T;
}

RefineResult refine_pose(const PatternIndex& index, const Eigen::Matrix3Xd& points, const Rigid& T0,
                         const RefineOptions& opt) {
  RefineResult r;
  r.T_projector_viewer = T0;
  for (int round = 0; round < opt.rounds; ++round) {
    const double tol = round == 0 ? opt.match_tolerance_first : opt.match_tolerance;
    if (match_points(index, points, r.T_projector_viewer, tol, r.match) < 4) return r;
    r.T_projector_viewer =
        lm_refine(index, points, r.match, r.T_projector_viewer, opt.iterations, opt);
  }
  r.inliers = match_points(index, points, r.T_projector_viewer, opt.match_tolerance, r.match);
  const double clip2 = opt.cost_clip * opt.cost_clip;
  double cost = 0.0, sq = 0.0, matched_cost = 0.0;
  const int n = static_cast<int>(points.cols());
  for (int i = 0; i < n; ++i) {
    if (r.match[i] < 0) {
      cost += clip2;
      continue;
    }
    const double c =
        std::min(clip2, whitened_sq(index, points.col(i), r.match[i], r.T_projector_viewer, opt));
    cost += c;
    matched_cost += c;
    const Eigen::Vector3d b =
        (r.T_projector_viewer.R * points.col(i) + r.T_projector_viewer.t).normalized();
    sq += (index.tangent(r.match[i]) * b).squaredNorm();
  }
  r.cost = n > 0 ? cost / n : 0.0;
  r.inlier_cost = r.inliers > 0 ? matched_cost / r.inliers : 0.0;
  r.rms = r.inliers > 0 ? std::sqrt(sq / r.inliers) : 0.0;
  r.ok = r.inliers >= 4;
  return r;
}

RefineResult refine_twin(const PatternIndex& index, const Eigen::Matrix3Xd& points,
                         const RefineResult& r, const RefineOptions& opt) {
  const Eigen::Matrix3d& M = index.twin();
  std::vector<int> relabel(r.match.size(), -1);
  int count = 0;
  for (std::size_t i = 0; i < r.match.size(); ++i)
    if (r.match[i] >= 0 && (relabel[i] = index.twin_dot(r.match[i])) >= 0) ++count;
  if (count < 4) return RefineResult{};
  const Rigid start{M * r.T_projector_viewer.R, M * r.T_projector_viewer.t};
  const Rigid T = lm_refine(index, points, relabel, start, 2 * opt.iterations, opt);
  return refine_pose(index, points, T, opt);
}

}  // namespace pt::pose
