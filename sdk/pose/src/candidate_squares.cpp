#include "patterntrack/pose/candidate_squares.h"

#include <Eigen/Eigenvalues>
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

// Dot i's six nearest neighbours as lattice vectors ordered by angle about the local
// surface normal, in `ring` (metres, viewer frame); false unless they form the whole
// lattice's ring (see dense_lattice_squares in the header). `near` holds the dots
// within a few spacings of i, nearest first, for the walks that follow.
bool dense_ring(const Eigen::Matrix3Xd& P, int i, const CandidateSquareOptions& opt,
                std::vector<std::pair<double, int>>& near, std::array<Eigen::Vector3d, 6>& ring) {
  const int n = static_cast<int>(P.cols());
  if (n < 7) return false;
  near.clear();
  for (int j = 0; j < n; ++j)
    if (j != i) near.push_back({(P.col(j) - P.col(i)).squaredNorm(), j});
  std::partial_sort(near.begin(), near.begin() + 6, near.end());
  const double shortest = std::sqrt(near[0].first), longest = std::sqrt(near[5].first);
  if (!(shortest > 0.0) || longest > opt.dense_ring_ratio * shortest) return false;
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  std::array<Eigen::Vector3d, 6> u;
  double mean = 0.0;
  for (int a = 0; a < 6; ++a) {
    u[a] = P.col(near[a].second) - P.col(i);
    scatter += u[a] * u[a].transpose();
    mean += u[a].norm() / 6.0;
  }
  const Eigen::Vector3d normal =
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(scatter).eigenvectors().col(
          0);  // the smallest spread: across the surface
  const Eigen::Vector3d e1 = (u[0] - normal * normal.dot(u[0])).normalized();
  const Eigen::Vector3d e2 = normal.cross(e1);
  std::array<std::pair<double, int>, 6> by_angle;
  for (int a = 0; a < 6; ++a) by_angle[a] = {std::atan2(u[a].dot(e2), u[a].dot(e1)), a};
  std::sort(by_angle.begin(), by_angle.end());
  for (int a = 0; a < 6; ++a) ring[a] = u[by_angle[a].second];
  // A lattice's ring is centrally symmetric, and each vector is the sum of its two
  // neighbours on the ring (a + b between a and b).
  const double tol = opt.dense_ring_tolerance * mean;
  for (int a = 0; a < 6; ++a) {
    if ((ring[(a + 3) % 6] + ring[a]).norm() > tol) return false;
    if ((ring[(a + 1) % 6] - ring[a] - ring[(a + 2) % 6]).norm() > tol) return false;
  }
  // Keep the dots within four ring spacings (the walks reach 2.5 of them).
  const double reach2 = 16.0 * near[5].first;
  near.erase(std::remove_if(near.begin() + 6, near.end(),
                            [&](const std::pair<double, int>& d) { return d.first > reach2; }),
             near.end());
  return true;
}

// Two candidate lists in turn (first, second, first, ...), without duplicates, at most
// `cap`.
std::vector<std::array<int, 4>> alternate(const std::vector<std::array<int, 4>>& first,
                                          const std::vector<std::array<int, 4>>& second,
                                          std::size_t cap) {
  std::vector<std::array<int, 4>> out;
  std::set<std::array<int, 4>> seen;
  for (std::size_t i = 0; i < std::max(first.size(), second.size()); ++i)
    for (const auto* list : {&first, &second}) {
      if (i >= list->size() || out.size() >= cap) continue;
      std::array<int, 4> key = (*list)[i];
      std::sort(key.begin(), key.end());
      if (seen.insert(key).second) out.push_back((*list)[i]);
    }
  return out;
}

}  // namespace

std::vector<std::array<int, 4>> dense_lattice_squares(const Eigen::Matrix3Xd& P,
                                                      const CandidateSquareOptions& opt) {
  std::vector<std::array<int, 4>> out;
  const int n = static_cast<int>(P.cols());
  if (n < 16) return out;
  const Eigen::Vector3d centroid = P.rowwise().mean();
  std::vector<std::pair<double, int>> order(n);
  for (int i = 0; i < n; ++i) order[i] = {(P.col(i) - centroid).squaredNorm(), i};
  std::sort(order.begin(), order.end());
  // The dense test: the first `probe` dots from the centre, of which dense_share must
  // have the ring (edge dots, outliers and holes do not).
  const int probe = std::min(n, 12);
  int tested = 0, dense = 0;
  std::vector<std::pair<double, int>> near;
  std::array<Eigen::Vector3d, 6> ring;
  std::set<std::array<int, 4>> seen;
  for (const auto& [dist2, i] : order) {
    (void)dist2;
    if (out.size() >= opt.max_candidates) break;
    if (tested == probe && dense < opt.dense_share * probe) return {};
    if (tested >= 4 * probe) break;  // far enough from the centre
    ++tested;
    if (!dense_ring(P, i, opt, near, ring)) {
      // A frame of one phase fails most rings: stop once the probe cannot pass.
      if (tested <= probe && dense + (probe - tested) < opt.dense_share * probe) return {};
      continue;
    }
    ++dense;
    const double tol = opt.dense_ring_tolerance * ring[0].norm();
    // The dot nearest to dot `from` + step among `near`, within tol of it, or -1.
    auto walk = [&](int from, const Eigen::Vector3d& step) {
      if (from < 0) return -1;
      const Eigen::Vector3d target = P.col(from) + step;
      int best = -1;
      double bd = tol * tol;
      for (const auto& [d2, j] : near) {
        (void)d2;
        const double d = (P.col(j) - target).squaredNorm();
        if (d < bd) {
          bd = d;
          best = j;
        }
      }
      return best;
    };
    for (int k = 0; k < 3; ++k) {
      // Pairing k: a, a + b, b consecutive on the ring; the square's sides a - b and
      // 2 (a + b), from dot i.
      const Eigen::Vector3d& a = ring[k];
      const Eigen::Vector3d& ab = ring[k + 1];
      const Eigen::Vector3d& b = ring[k + 2];
      const int c1 = walk(walk(i, a), -b);
      const int c3 = walk(walk(i, ab), ab);
      const int c2 = walk(walk(c1, ab), ab);
      if (c1 < 0 || c2 < 0 || c3 < 0) continue;
      // The far corner agrees from both sides (the lattice is locally affine).
      if ((P.col(c2) - P.col(c3) - (P.col(c1) - P.col(i))).norm() > tol) continue;
      std::array<int, 4> quad{i, c1, c2, c3};
      if ((P.col(c1) - P.col(i)).cross(P.col(c3) - P.col(i)).dot(P.col(i)) < 0.0)
        quad = {i, c3, c2, c1};
      std::array<int, 4> key = quad;
      std::sort(key.begin(), key.end());
      if (seen.insert(key).second && out.size() < opt.max_candidates) out.push_back(quad);
    }
  }
  if (tested < probe && dense < opt.dense_share * tested) return {};
  return out;
}

std::vector<std::array<int, 4>> sheared_squares(const Eigen::Matrix3Xd& P,
                                                const CandidateSquareOptions& opt) {
  std::vector<std::array<int, 4>> out;
  const int n = static_cast<int>(P.cols());
  if (n < 4 || !(opt.max_stretch > 0.0)) return out;
  const int k = std::min(opt.sheared_neighbours, n - 1);
  const Eigen::Vector3d centroid = P.rowwise().mean();
  std::vector<std::pair<double, int>> order(n);
  for (int i = 0; i < n; ++i) order[i] = {(P.col(i) - centroid).squaredNorm(), i};
  std::sort(order.begin(), order.end());
  std::set<std::array<int, 4>> seen;
  std::vector<std::pair<double, int>> near(n);  // the other dots by distance from dot i
  struct Cell {
    double stretch;
    std::array<int, 4> quad;
    Eigen::Vector3d u, v;  // its sides from the dot, metres
  };
  std::vector<Cell> cells, kept;
  for (const auto& [dist2, i] : order) {
    (void)dist2;
    if (out.size() >= opt.max_candidates) break;
    const Eigen::Vector3d pi = P.col(i);
    int m = 0;
    for (int j = 0; j < n; ++j)
      if (j != i) near[m++] = {(P.col(j) - pi).squaredNorm(), j};
    std::sort(near.begin(), near.begin() + m);
    cells.clear();
    for (int x = 0; x < k; ++x)
      for (int y = x + 1; y < k; ++y) {
        const int j = near[x].second, l = near[y].second;
        const Eigen::Vector3d u = P.col(j) - pi, v = P.col(l) - pi;
        // Stretch: the ratio of the singular values of [u v], from its Gram matrix.
        const double uu = u.squaredNorm(), vv = v.squaredNorm(), uv = u.dot(v);
        const double half_trace = 0.5 * (uu + vv), det = uu * vv - uv * uv;
        const double spread = std::sqrt(std::max(0.0, half_trace * half_trace - det));
        const double lo = half_trace - spread, hi = half_trace + spread;
        if (!(lo > 0.0) || hi > opt.max_stretch * opt.max_stretch * lo) continue;
        // The fourth corner: the dot nearest to the parallelogram's.
        const Eigen::Vector3d pred = pi + u + v;
        const double side = std::sqrt(std::min(uu, vv));
        const double reach2 = 1.4 * std::pow(std::sqrt(uu) + std::sqrt(vv), 2);  // the cell
        int c = -1;
        double best = std::pow(opt.fourth_tolerance * side, 2);
        for (int e = 0; e < m && near[e].first <= reach2; ++e) {
          const double d = (P.col(near[e].second) - pred).squaredNorm();
          if (d < best && near[e].second != j && near[e].second != l) {
            best = d;
            c = near[e].second;
          }
        }
        if (c < 0) continue;
        // A cell of the lattice holds no other dot, inside or on its sides (a cell of two
        // or more would; a dot off the surface does not count).
        const Eigen::Vector3d normal = u.cross(v).normalized();
        bool empty = true;
        for (int e = 0; e < m && empty && near[e].first <= reach2; ++e) {
          const int q = near[e].second;
          if (q == j || q == l || q == c) continue;
          const Eigen::Vector3d w = P.col(q) - pi;
          if (std::abs(normal.dot(w)) > 0.5 * side) continue;
          const double wu = w.dot(u), wv = w.dot(v);
          const double alpha = (vv * wu - uv * wv) / det, beta = (uu * wv - uv * wu) / det;
          const double margin = 0.15;
          empty =
              !(alpha > -margin && alpha < 1.0 + margin && beta > -margin && beta < 1.0 + margin);
        }
        if (!empty) continue;
        std::array<int, 4> quad{i, j, c, l};
        if (u.cross(v).dot(pi) < 0.0) quad = {i, l, c, j};
        cells.push_back({std::sqrt(hi / lo), quad, u, v});
      }
    std::stable_sort(cells.begin(), cells.end(),
                     [](const Cell& a, const Cell& b) { return a.stretch < b.stretch; });
    // One placement per basis: the cells on the dot's other sides (u or v reversed) give
    // the same pose but for a lattice shift, which the search's relabelling reaches.
    kept.clear();
    for (const Cell& c : cells) {
      const double tol2 = 0.1 * std::min(c.u.squaredNorm(), c.v.squaredNorm());
      auto same = [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
        return (a - b).squaredNorm() < tol2 || (a + b).squaredNorm() < tol2;
      };
      bool placed = false;
      for (const Cell& o : kept)
        placed = placed || (same(c.u, o.u) && same(c.v, o.v)) || (same(c.u, o.v) && same(c.v, o.u));
      if (placed) continue;
      kept.push_back(c);
      std::array<int, 4> key = c.quad;
      std::sort(key.begin(), key.end());
      if (out.size() < opt.max_candidates && seen.insert(key).second) out.push_back(c.quad);
    }
  }
  return out;
}

std::vector<std::array<int, 4>> candidate_squares(const Eigen::Matrix3Xd& P,
                                                  const CandidateSquareOptions& opt) {
  const std::vector<std::array<int, 4>> plain = find_squares(P, opt, opt.neighbours, 0.25);
  // One of each in turn: a frame of one phase is served by the first list, a mix by
  // the second, and neither kind of frame waits long for its own kind of square.
  if (opt.mixed_phases)
    return alternate(plain, find_squares(P, opt, opt.mixed_neighbours, opt.mixed_centre_tolerance),
                     opt.max_candidates);
  if (opt.missing_corner || !(opt.max_stretch > 0.0)) return plain;
  // Likewise a frame lit head-on by the first list, one lit at a grazing angle by the
  // stretched lattice's cells.
  return alternate(plain, sheared_squares(P, opt), opt.max_candidates);
}

}  // namespace pt::pose
