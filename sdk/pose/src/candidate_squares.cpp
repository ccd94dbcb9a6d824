#include "patterntrack/pose/candidate_squares.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <set>

namespace pt::pose {

namespace {

// Candidates with k nearest neighbours per dot and the centre test at centre_tolerance,
// ordered from the cloud's centre outwards (see the header).
std::vector<std::array<int, 4>> find_squares(const Eigen::Matrix3Xd& P,
                                             const CandidateSquareOptions& opt, int neighbours,
                                             double centre_tolerance) {
  const int n = static_cast<int>(P.cols());
  std::vector<std::array<int, 4>> out;
  if (n < 4) return out;
  const int k = std::min(neighbours, n - 1);

  // k nearest neighbours of a dot (brute force; N is a few hundred at most), found on
  // first use: the search visits only the dots near the centre and their neighbours.
  std::vector<int> knn(static_cast<std::size_t>(n) * k, -1);
  std::vector<std::pair<double, int>> buf(n);
  auto nbr = [&](int i, int a) {
    int* row = &knn[static_cast<std::size_t>(i) * k];
    if (row[0] < 0) {
      int m = 0;
      for (int j = 0; j < n; ++j)
        if (j != i) buf[m++] = {(P.col(j) - P.col(i)).squaredNorm(), j};
      std::partial_sort(buf.begin(), buf.begin() + k, buf.begin() + m);
      for (int b = 0; b < k; ++b) row[b] = buf[b].second;
    }
    return row[a];
  };

  // Visit dots from the centroid outwards.
  const Eigen::Vector3d centroid = P.rowwise().mean();
  std::vector<std::pair<double, int>> order(n);
  for (int i = 0; i < n; ++i) order[i] = {(P.col(i) - centroid).squaredNorm(), i};
  std::sort(order.begin(), order.end());

  const double cmin = std::cos(opt.max_angle_deg * M_PI / 180.0);
  const double cmax = std::cos(opt.min_angle_deg * M_PI / 180.0);
  std::set<std::array<int, 4>> seen;
  std::vector<std::pair<double, std::array<int, 4>>> found;

  for (const auto& [dist2, i] : order) {
    (void)dist2;
    if (found.size() >= opt.max_candidates) break;  // enough from the dots nearest the centre
    const Eigen::Vector3d pi = P.col(i);
    for (int a = 0; a < k; ++a) {
      for (int b = a + 1; b < k; ++b) {
        const int j = nbr(i, a), l = nbr(i, b);
        const Eigen::Vector3d u = P.col(j) - pi, v = P.col(l) - pi;
        const double nu = u.norm(), nv = v.norm();
        if (!(nu > 0.0 && nv > 0.0)) continue;
        if (std::max(nu, nv) > opt.max_side_ratio * std::min(nu, nv)) continue;
        const double c = u.dot(v) / (nu * nv);
        if (c < cmin || c > cmax) continue;
        const Eigen::Vector3d pred = P.col(j) + v;
        const double side = 0.5 * (nu + nv);
        // Fourth corner: nearest dot to the prediction among the neighbours of j and l.
        int m = -1;
        double bd = std::pow(opt.fourth_tolerance * side, 2);
        for (int q : {j, l})
          for (int e = 0; e < k; ++e) {
            const int cand = nbr(q, e);
            if (cand == i || cand == j || cand == l) continue;
            const double d = (P.col(cand) - pred).squaredNorm();
            if (d < bd) {
              bd = d;
              m = cand;
            }
          }
        if ((m < 0) != opt.missing_corner) continue;
        // The fourth corner's point: the dot, or the parallelogram's where it is missing.
        const Eigen::Vector3d pm = m >= 0 ? Eigen::Vector3d(P.col(m)) : pred;
        // Quad i, j, m, l; opposite sides (i-j vs l-m, i-l vs j-m).
        const double s_jm = (pm - P.col(j)).norm(), s_lm = (pm - P.col(l)).norm();
        if (std::max(nu, s_lm) > opt.max_opposite_ratio * std::min(nu, s_lm)) continue;
        if (std::max(nv, s_jm) > opt.max_opposite_ratio * std::min(nv, s_jm)) continue;
        const double d1 = (pm - pi).norm(), d2 = (P.col(l) - P.col(j)).norm();
        const double smax = std::max({nu, nv, s_jm, s_lm});
        if (std::min(d1, d2) <= 1.05 * smax) continue;
        const Eigen::Vector3d nrm = u.cross(v).normalized();
        if (std::abs(nrm.dot(pm - pi)) > opt.planarity_tolerance * side) continue;
        // No dot at the centre.
        const Eigen::Vector3d centre = 0.25 * (pi + P.col(j) + pm + P.col(l));
        bool centre_dot = false;
        for (int q : {i, j, l, m})
          for (int e = 0; e < k && !centre_dot && q >= 0; ++e)
            centre_dot = (P.col(nbr(q, e)) - centre).norm() < centre_tolerance * side;
        if (centre_dot) continue;

        std::array<int, 4> quad{i, j, m, l};
        if (u.cross(v).dot(pi) < 0.0) quad = {i, l, m, j};
        std::array<int, 4> key = quad;
        std::sort(key.begin(), key.end());
        if (!seen.insert(key).second) continue;
        found.push_back({(centre - centroid).squaredNorm(), quad});
      }
    }
  }
  std::stable_sort(found.begin(), found.end(),
                   [](const auto& x, const auto& y) { return x.first < y.first; });
  for (const auto& f : found) {
    if (out.size() >= opt.max_candidates) break;
    out.push_back(f.second);
  }
  return out;
}

}  // namespace

std::vector<std::array<int, 4>> candidate_squares(const Eigen::Matrix3Xd& P,
                                                  const CandidateSquareOptions& opt) {
  const std::vector<std::array<int, 4>> plain = find_squares(P, opt, opt.neighbours, 0.25);
  if (!opt.mixed_phases) return plain;
  // One of each in turn: a frame of one phase is served by the first list, a mix by
  // the second, and neither kind of frame waits long for its own kind of square.
  const std::vector<std::array<int, 4>> mixed =
      find_squares(P, opt, opt.mixed_neighbours, opt.mixed_centre_tolerance);
  std::vector<std::array<int, 4>> out;
  std::set<std::array<int, 4>> seen;
  for (std::size_t i = 0; i < std::max(plain.size(), mixed.size()); ++i)
    for (const auto* list : {&plain, &mixed}) {
      if (i >= list->size() || out.size() >= opt.max_candidates) continue;
      std::array<int, 4> key = (*list)[i];
      std::sort(key.begin(), key.end());
      if (seen.insert(key).second) out.push_back((*list)[i]);
    }
  return out;
}

}  // namespace pt::pose
