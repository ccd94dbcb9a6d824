#include "emitter_timing_model.h"

#include <cmath>

namespace pt::sim {

EmitterTimingModel::EmitterTimingModel(int emitter_id, const EmitterTimingParams& params)
    : id_(emitter_id), params_(params) {}

double EmitterTimingModel::cycles_at(double t_ns) const {
  // f(s) = f0 (1 + 1e-6 (o + a s)), s seconds since cycle 0; N = integral of f.
  const double s = (t_ns - static_cast<double>(params_.first_cycle_ns)) * 1e-9;
  const double a = params_.drift_ppm_per_min / 60.0;
  return params_.cycle_hz * (s + 1e-6 * (params_.clock_offset_ppm * s + 0.5 * a * s * s));
}

double EmitterTimingModel::cycle_start_ns(int64_t cycle) const {
  double t = static_cast<double>(params_.first_cycle_ns) +
             static_cast<double>(cycle) * 1e9 / params_.cycle_hz;
  for (int i = 0; i < 3; ++i) {  // Newton on cycles_at(t) = cycle
    const double s = (t - static_cast<double>(params_.first_cycle_ns)) * 1e-9;
    const double f = params_.cycle_hz *
                     (1 + 1e-6 * (params_.clock_offset_ppm + params_.drift_ppm_per_min / 60.0 * s));
    t -= (cycles_at(t) - static_cast<double>(cycle)) / f * 1e9;
  }
  return t;
}

std::vector<Emission> EmitterTimingModel::emissions_overlapping(int64_t t0, int64_t t1) const {
  std::vector<Emission> out;
  const bool train = params_.order == EmissionOrder::kFourPhaseTrain;
  const int per_cycle = train ? 4 : 1;
  const int64_t tail = params_.pulse_ns + (train ? 3 * params_.train_spacing_ns : 0);
  const auto c0 = static_cast<int64_t>(std::floor(cycles_at(static_cast<double>(t0 - tail)))) - 1;
  const auto c1 = static_cast<int64_t>(std::ceil(cycles_at(static_cast<double>(t1)))) + 1;
  for (int64_t c = c0; c <= c1; ++c) {
    const double base = cycle_start_ns(c);
    for (int j = 0; j < per_cycle; ++j) {
      Emission e;
      e.start_ns = static_cast<int64_t>(
          std::llround(base + j * static_cast<double>(params_.train_spacing_ns)));
      e.duration_ns = params_.pulse_ns;
      if (e.start_ns + e.duration_ns <= t0 || e.start_ns >= t1) continue;
      bool off = false;
      for (const auto& [from, to] : params_.absent) off |= e.start_ns >= from && e.start_ns < to;
      if (off) continue;
      const int64_t rot = train ? j : ((c % 4) + 4) % 4;
      e.phase = params_.phase_order[rot];
      e.index = c * per_cycle + j;
      e.emitter = id_;
      out.push_back(e);
    }
  }
  return out;
}

}  // namespace pt::sim
