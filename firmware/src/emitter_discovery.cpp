#include "emitter_discovery.h"

#include <algorithm>
#include <cmath>

namespace pt::fw {

EmitterDiscovery::EmitterDiscovery(double cycle_ns, const DiscoveryParams& params)
    : cycle_ns_(cycle_ns),
      params_(params),
      score_(static_cast<std::size_t>(std::ceil(cycle_ns / static_cast<double>(params.bin_ns))),
             0.0),
      covered_(score_.size(), false) {}

void EmitterDiscovery::reset() {
  std::fill(score_.begin(), score_.end(), 0.0);
  std::fill(covered_.begin(), covered_.end(), false);
}

double EmitterDiscovery::phase_of(double t_ns) const {
  const double r = std::fmod(t_ns, cycle_ns_);
  return r < 0 ? r + cycle_ns_ : r;
}

void EmitterDiscovery::add_frame(const FrameCoverage& c, const std::vector<EmissionBand>& bands) {
  last_frame_ns_ = c.last_ns;
  const double bin = static_cast<double>(params_.bin_ns);
  const int n = static_cast<int>(score_.size());
  std::vector<int> state(n, 0);  // 0 not covered, 1 covered dark, 2 lit
  const double c0 = static_cast<double>(c.first_ns), c1 = static_cast<double>(c.last_ns);
  // Bins wholly inside the coverage are covered; those a band holds are lit.
  for (double t = std::ceil(c0 / bin) * bin; t + bin <= c1; t += bin) {
    const int j = std::min(n - 1, static_cast<int>(phase_of(t) / bin));
    state[j] = std::max(state[j], 1);
  }
  for (const EmissionBand& b : bands) {
    const double lo = std::max(static_cast<double>(b.earliest_ns), c0 - bin);
    const double hi = std::min(static_cast<double>(b.latest_ns), c1 + bin);
    for (double t = std::floor(lo / bin) * bin; t <= hi; t += bin) {
      const int j = std::min(n - 1, static_cast<int>(phase_of(t) / bin));
      state[j] = 2;
    }
  }
  for (int j = 0; j < n; ++j) {
    score_[j] *= params_.fade;
    if (state[j] == 2) score_[j] += 1.0;
    if (state[j] == 1) score_[j] -= params_.dark_weight;
    if (state[j] > 0) covered_[j] = true;
  }
}

double EmitterDiscovery::covered_fraction() const {
  return static_cast<double>(std::count(covered_.begin(), covered_.end(), true)) /
         static_cast<double>(covered_.size());
}

void EmitterDiscovery::forget(double t_ns, double half_width_ns) {
  const double bin = static_cast<double>(params_.bin_ns);
  const int n = static_cast<int>(score_.size());
  for (double t = t_ns - half_width_ns; t <= t_ns + half_width_ns; t += bin) {
    score_[std::min(n - 1, static_cast<int>(phase_of(t) / bin))] = 0;
  }
}

std::vector<PulseCandidate> EmitterDiscovery::candidates(const std::vector<double>& taken,
                                                         double exclusion_ns) const {
  const int n = static_cast<int>(score_.size());
  const double bin = static_cast<double>(params_.bin_ns);
  std::vector<PulseCandidate> out;
  // Start the circular scan at a bin below the threshold so no run is cut in two.
  int start = 0;
  while (start < n && score_[start] >= params_.min_score) ++start;
  if (start == n) return out;  // everything lit: nothing to single out
  for (int i = 1; i <= n; ++i) {
    const int j0 = (start + i) % n;
    if (score_[j0] < params_.min_score) continue;
    // A run above threshold is one candidate: the pulse lies somewhere in it.
    int len = 0;
    double peak = 0;
    while (len < n && score_[(j0 + len) % n] >= params_.min_score) {
      peak = std::max(peak, score_[(j0 + len) % n]);
      ++len;
    }
    const int first = 0, last = len - 1;
    i += len;
    // Phase (from bin j0 + first) to an absolute time: the latest such time
    // not after the newest frame.
    const double phase_lo = static_cast<double>(j0 + first) * bin;
    const double width = static_cast<double>(last - first + 1) * bin;
    const double newest = static_cast<double>(last_frame_ns_);
    double t_lo = newest - phase_of(newest) + phase_lo;
    while (t_lo > newest) t_lo -= cycle_ns_;
    bool near_taken = false;
    for (double t : taken) {
      double d = std::fmod(std::abs(t - (t_lo + 0.5 * width)), cycle_ns_);
      d = std::min(d, cycle_ns_ - d);
      if (d < exclusion_ns) near_taken = true;
    }
    if (near_taken) continue;
    out.push_back({static_cast<int64_t>(t_lo), static_cast<int64_t>(t_lo + width), peak});
  }
  return out;
}

}  // namespace pt::fw
