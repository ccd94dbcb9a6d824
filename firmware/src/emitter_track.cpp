#include "emitter_track.h"

#include <algorithm>
#include <cmath>

namespace pt::fw {
namespace {
constexpr double kFloor = 1e-12;  // no offset is ever ruled out for good
}  // namespace

EmitterTrack::EmitterTrack(int id, int64_t earliest_ns, int64_t latest_ns, double period_ns,
                           const TrackParams& params)
    : id_(id),
      params_(params),
      anchor_ns_(0.5 * static_cast<double>(earliest_ns + latest_ns)),
      period_ns_(period_ns),
      period_sigma_ns_(period_ns * params.initial_period_ppm * 1e-6),
      p_(2 * params.half_bins + 1, kFloor),
      last_t_ns_(latest_ns) {
  const double half = 0.5 * static_cast<double>(latest_ns - earliest_ns);
  for (int j = 0; j < static_cast<int>(p_.size()); ++j) {
    if (std::abs(offset_ns(j)) <= half + 0.5 * static_cast<double>(params_.bin_ns)) p_[j] = 1.0;
  }
  moments();
}

double EmitterTrack::predicted_ns(int64_t index) const {
  return anchor_ns_ + static_cast<double>(index - anchor_index_) * period_ns_ + mean_;
}

double EmitterTrack::median_ns(int64_t index) const {
  double total = 0;
  for (double v : p_) total += v;
  double acc = 0;
  int j = 0;
  for (; j < static_cast<int>(p_.size()); ++j) {
    acc += p_[j];
    if (acc >= 0.5 * total) break;
  }
  return anchor_ns_ + static_cast<double>(index - anchor_index_) * period_ns_ + offset_ns(j);
}

int64_t EmitterTrack::nearest_index(double t_ns) const {
  return anchor_index_ +
         static_cast<int64_t>(std::llround((t_ns - anchor_ns_ - mean_) / period_ns_));
}

void EmitterTrack::moments() {
  double s0 = 0, s1 = 0, s2 = 0;
  for (int j = 0; j < static_cast<int>(p_.size()); ++j) {
    s0 += p_[j];
    s1 += p_[j] * offset_ns(j);
  }
  mean_ = s1 / s0;
  for (int j = 0; j < static_cast<int>(p_.size()); ++j) {
    const double d = offset_ns(j) - mean_;
    s2 += p_[j] * d * d;
  }
  sigma_ = std::sqrt(s2 / s0);
}

void EmitterTrack::predict(int64_t t_ns) {
  const double dt_s = std::max(0.0, static_cast<double>(t_ns - last_t_ns_) * 1e-9);
  last_t_ns_ = t_ns;
  // Period error grows the spread in proportion to the emissions since the
  // last sighting (a bias, not a random walk); the random walk by sqrt(time).
  const double k_before = static_cast<double>(unseen_emissions_);
  unseen_emissions_ += static_cast<int64_t>(std::llround(dt_s * 1e9 / period_ns_));
  const double k_after = static_cast<double>(unseen_emissions_);
  const double drift_var =
      period_sigma_ns_ * period_sigma_ns_ * (k_after * k_after - k_before * k_before);
  pending_var_ += drift_var + params_.random_walk_ns_per_s * params_.random_walk_ns_per_s * dt_s;
  const double bin = static_cast<double>(params_.bin_ns);
  if (pending_var_ < 0.25 * bin * bin) return;
  const double s = std::sqrt(pending_var_) / bin;  // kernel sigma in bins
  pending_var_ = 0;
  const int reach = std::min(params_.half_bins, static_cast<int>(std::ceil(3 * s)));
  std::vector<double> kernel(2 * reach + 1);
  for (int i = -reach; i <= reach; ++i) kernel[i + reach] = std::exp(-0.5 * i * i / (s * s));
  std::vector<double> out(p_.size(), 0.0);
  const int n = static_cast<int>(p_.size());
  for (int j = 0; j < n; ++j) {
    if (p_[j] <= kFloor) continue;
    for (int i = -reach; i <= reach; ++i) {
      const int m = j + i;
      if (m >= 0 && m < n) out[m] += p_[j] * kernel[i + reach];
    }
  }
  for (double& v : out) v = std::max(v, kFloor);
  p_ = std::move(out);
  moments();
}

TrackEvidence EmitterTrack::update(const FrameCoverage& c, const std::vector<EmissionBand>& bands) {
  const int n = static_cast<int>(p_.size());
  const double reach = static_cast<double>(params_.half_bins * params_.bin_ns);
  const double c0 = static_cast<double>(c.first_ns), c1 = static_cast<double>(c.last_ns);
  const int64_t k0 = nearest_index(c0 - reach) - 1, k1 = nearest_index(c1 + reach) + 1;
  double total = 0, visible = 0, seen = 0;
  std::vector<double> post(n);
  for (int j = 0; j < n; ++j) {
    bool vis = false, lit = false;
    for (int64_t k = k0; k <= k1; ++k) {
      const double t =
          anchor_ns_ + static_cast<double>(k - anchor_index_) * period_ns_ + offset_ns(j);
      if (t < c0 || t >= c1) continue;
      vis = true;
      for (const EmissionBand& b : bands) {
        if (t >= static_cast<double>(b.earliest_ns) && t <= static_cast<double>(b.latest_ns)) {
          lit = true;
          break;
        }
      }
    }
    total += p_[j];
    if (vis) visible += p_[j];
    if (lit) seen += p_[j];
    // A pulse in the coverage shows (or fails to: p_miss); a band the pulse
    // cannot explain came from something else (p_false).
    const double like = vis ? (lit ? 1.0 - params_.p_miss : params_.p_miss)
                            : (bands.empty() ? 1.0 - params_.p_false : params_.p_false);
    post[j] = p_[j] * like;
  }
  TrackEvidence ev{visible / total, seen / total};
  const double sigma_before = sigma_;
  double sum = 0;
  for (double v : post) sum += v;
  if (sum > 1e-6 * total) {
    for (int j = 0; j < n; ++j) p_[j] = std::max(post[j] / sum, kFloor);
  }
  if (ev.visible > 0.7 && ev.seen < 0.3 * ev.visible) {
    ++misses_;
  } else if (ev.seen > 0.5) {
    misses_ = 0;
    ++hits_;
  }
  moments();
  recentre();
  // Anchor at this frame so that a new period leaves the present prediction alone.
  const int64_t k_now = nearest_index(0.5 * (c0 + c1));
  anchor_ns_ += static_cast<double>(k_now - anchor_index_) * period_ns_;
  anchor_index_ = k_now;
  // A sighting that narrowed the histogram pins the phase: the period's
  // bias starts again from zero and the time feeds the period fit. (A lit
  // window around a narrow histogram says nothing new and does neither.)
  const bool informative = sigma_ < 0.9 * sigma_before;
  if (informative && ev.seen > 0.5 && sigma_ < params_.confident_sigma_ns) {
    unseen_emissions_ = 0;
    samples_.push_back({anchor_index_, anchor_ns_ + mean_});
    const auto keep = static_cast<int64_t>(params_.period_history_s * 1e9 / period_ns_);
    while (!samples_.empty() && samples_.front().index < anchor_index_ - keep) samples_.pop_front();
    refit_period();
  }
  return ev;
}

void EmitterTrack::recentre() {
  const int shift = static_cast<int>(std::lround(mean_ / static_cast<double>(params_.bin_ns)));
  if (std::abs(shift) < 2) return;
  const int n = static_cast<int>(p_.size());
  std::vector<double> out(n, kFloor);
  for (int j = 0; j < n; ++j) {
    const int m = j - shift;
    if (m >= 0 && m < n) out[m] = p_[j];
  }
  p_ = std::move(out);
  anchor_ns_ += static_cast<double>(shift) * static_cast<double>(params_.bin_ns);
  moments();
}

void EmitterTrack::refit_period() {
  const auto n = static_cast<double>(samples_.size());
  if (samples_.size() < 6) return;
  const int64_t span = samples_.back().index - samples_.front().index;
  if (span < 30) return;
  // Least squares t = a + b k, k relative to the first sample.
  double sk = 0, st = 0;
  const int64_t k_ref = samples_.front().index;
  const double t_ref = samples_.front().start_ns;
  for (const Sample& s : samples_) {
    sk += static_cast<double>(s.index - k_ref);
    st += s.start_ns - t_ref;
  }
  const double mk = sk / n, mt = st / n;
  double sxx = 0, sxy = 0;
  for (const Sample& s : samples_) {
    const double dk = static_cast<double>(s.index - k_ref) - mk;
    sxx += dk * dk;
    sxy += dk * (s.start_ns - t_ref - mt);
  }
  const double b = sxy / sxx;
  double ss = 0;
  for (const Sample& s : samples_) {
    const double r = s.start_ns - t_ref - mt - b * (static_cast<double>(s.index - k_ref) - mk);
    ss += r * r;
  }
  // Residual floor: the histogram resolution (one bin), so a short run of
  // agreeing samples does not claim more than the grid can say.
  const double bin = static_cast<double>(params_.bin_ns);
  const double resid = std::max(std::sqrt(ss / std::max(1.0, n - 2)), 0.5 * bin);
  period_ns_ = b;
  period_sigma_ns_ = resid / std::sqrt(sxx);
}

}  // namespace pt::fw
