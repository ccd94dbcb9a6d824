// EmitterTrack: one periodic pulse of one emitter, followed over time.
//
// Emission k of the track starts at anchor_ns + (k - anchor_index) period_ns
// + phi, where phi is unknown and held as a histogram over a grid of offsets
// (bin_ns apart, +-half_bins) around the prediction. Each frame says, for
// every offset, whether a pulse there would have been seen (its time inside
// the frame's coverage) and whether a band of the frame explains it; an
// emission the frame should have seen but did not is evidence against that
// offset (p_miss: dots can be absent for other reasons). So a lit global
// shutter window or a rolling-shutter band narrows phi, and so does a dark
// window; a band that only a pulse elsewhere could have missed counts for
// the offsets that explain it (p_false: other emitters light bands too). Between frames the
// histogram widens by the period's uncertainty (the phone's clock: +-50 ppm, drifting) and a small
// random walk.
//
// The period is the slope of a least-squares line through the track's
// confident emission times over the last period_history_s seconds; it starts
// at the nominal cycle of the emitter on the module clock.
#pragma once

#include <cstdint>
#include <deque>
#include <vector>

#include "emission_bands.h"

namespace pt::fw {

struct TrackParams {
  int64_t bin_ns = 10'000;               // histogram resolution
  int half_bins = 300;                   // offsets held: +-half_bins bins (+-3 ms)
  double p_miss = 0.05;                  // a visible pulse leaves no band (occlusion, out of view)
  double p_false = 0.1;                  // a frame has a band that this pulse does not explain
  double random_walk_ns_per_s = 20'000;  // rms growth of phi per sqrt(second) besides the period
  double initial_period_ppm = 100;       // period uncertainty at birth (phone and module clocks)
  double confident_sigma_ns = 200'000;   // spread below which an emission time feeds the period
  double period_history_s = 30;          // emission times kept for the period fit
  int lost_after_misses = 8;             // frames in a row that should have seen it and did not
};

// What one frame said about one track.
struct TrackEvidence {
  double visible = 0;  // probability the track's pulse fell in the frame's coverage
  double seen = 0;     // probability it fell in a band
};

class EmitterTrack {
 public:
  // A track born from discovery: the pulse starts in [earliest_ns, latest_ns]
  // (one emission), cycle period period_ns on the module clock.
  EmitterTrack(int id, int64_t earliest_ns, int64_t latest_ns, double period_ns,
               const TrackParams& params);

  int id() const { return id_; }
  double period_ns() const { return period_ns_; }
  // Start of emission k (posterior mean), module clock ns.
  double predicted_ns(int64_t index) const;
  // Posterior median of emission k's start.
  double median_ns(int64_t index) const;
  // Index of the emission whose predicted start is nearest t_ns.
  int64_t nearest_index(double t_ns) const;
  double sigma_ns() const { return sigma_; }
  int consecutive_misses() const { return misses_; }
  bool lost() const { return misses_ >= params_.lost_after_misses; }
  int64_t emissions_seen() const { return hits_; }

  // Widen for the time since the last frame (t_ns: this frame's coverage centre).
  void predict(int64_t t_ns);
  // Fold in one frame: its coverage and bands.
  TrackEvidence update(const FrameCoverage& coverage, const std::vector<EmissionBand>& bands);

 private:
  double offset_ns(int bin) const {
    return static_cast<double>((bin - params_.half_bins) * params_.bin_ns);
  }
  void recentre();
  void refit_period();
  void moments();

  int id_;
  TrackParams params_;
  int64_t anchor_index_ = 0;
  double anchor_ns_ = 0;  // predicted start of emission anchor_index_ at phi = 0
  double period_ns_;
  double period_sigma_ns_;
  std::vector<double> p_;  // histogram over phi
  double mean_ = 0, sigma_ = 0;
  int64_t last_t_ns_ = 0;
  int64_t unseen_emissions_ = 0;  // emissions since the last confident sighting
  double pending_var_ = 0;        // spread owed to the histogram, ns^2 (applied a bin at a time)
  int misses_ = 0;
  int64_t hits_ = 0;
  struct Sample {
    int64_t index;
    double start_ns;
  };
  std::deque<Sample> samples_;
};

}  // namespace pt::fw
