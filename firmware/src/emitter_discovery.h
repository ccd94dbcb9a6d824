// EmitterDiscovery: finds pulses the camera sees, before any track exists.
//
// Every emitter repeats at about the nominal cycle (60 Hz on its phone's
// clock, +-50 ppm), so over a second or two every pulse sits at a fixed phase
// of that cycle on the module clock. Discovery holds a score per phase bin of
// one cycle: a frame that covered the phase adds one when a band explains a
// pulse there and takes one away when none does; scores fade so that what
// left (a phone that went away) is forgotten. Runs of high score are the
// candidates; each becomes an EmitterTrack unless a track already holds it.
#pragma once

#include <cstdint>
#include <vector>

#include "emission_bands.h"

namespace pt::fw {

struct DiscoveryParams {
  int64_t bin_ns = 50'000;
  double min_score = 0.9;    // a candidate's peak score (one lit frame is enough)
  double fade = 0.97;        // score kept per frame
  double dark_weight = 1.0;  // score taken by a frame that covered the phase and saw nothing
};

struct PulseCandidate {
  int64_t earliest_ns = 0;  // one pulse of the candidate started in [earliest_ns, latest_ns]
  int64_t latest_ns = 0;
  double score = 0;
};

class EmitterDiscovery {
 public:
  EmitterDiscovery(double cycle_ns, const DiscoveryParams& params);

  void add_frame(const FrameCoverage& coverage, const std::vector<EmissionBand>& bands);
  // Candidates whose phase lies farther than exclusion_ns from every phase in
  // taken_ns (module-clock times of pulses already tracked), latest first.
  std::vector<PulseCandidate> candidates(const std::vector<double>& taken_ns,
                                         double exclusion_ns) const;
  // Share of the cycle's phases covered by at least one frame since reset.
  double covered_fraction() const;
  double cycle_ns() const { return cycle_ns_; }
  void forget(double t_ns, double half_width_ns);  // clear the phases around a time
  void reset();

 private:
  double phase_of(double t_ns) const;

  double cycle_ns_;
  DiscoveryParams params_;
  std::vector<double> score_;
  std::vector<bool> covered_;
  int64_t last_frame_ns_ = 0;  // the newest frame's coverage end (candidates are placed before it)
};

}  // namespace pt::fw
