#include "emission_bands.h"

#include <algorithm>
#include <cmath>
#include <numeric>

namespace pt::fw {

double band_height_px(const SensorGeometry& g, int64_t exposure_ns) {
  if (!g.rolling_shutter) return g.stream_rows;
  return static_cast<double>(exposure_ns) /
         (static_cast<double>(g.line_ns) * g.sensor_rows_per_stream_row);
}

FrameCoverage frame_coverage(const FrameMetadata& md, const SensorGeometry& g) {
  const int64_t ts = md.sensor_timestamp_ns;
  const int64_t e = md.exposure_ns;
  if (!g.rolling_shutter) return {ts - e, ts};
  // Half a band inside the sensor at either end.
  const auto half = static_cast<int64_t>(static_cast<double>(e) / 2);
  return {ts - e + half, ts + static_cast<int64_t>(g.readout_ns()) - half};
}

std::vector<EmissionBand> find_emission_bands(const FrameMetadata& md, const SensorGeometry& g,
                                              const std::vector<double>& rows, const BandParams& p,
                                              std::vector<int>* order_out) {
  std::vector<int> order(rows.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](int a, int b) { return rows[a] < rows[b]; });
  std::vector<EmissionBand> bands;
  const int64_t ts = md.sensor_timestamp_ns;
  const int64_t e = md.exposure_ns;
  const double height = band_height_px(g, e);
  const double split_gap = g.rolling_shutter ? std::max(1.0, p.split_gap_fraction * height)
                                             : 1e300;  // one band per global frame
  const double noise_ns = g.row_offset_ns(p.row_noise_px) - g.row_offset_ns(0) +
                          0.5 * g.sensor_rows_per_stream_row * static_cast<double>(g.line_ns);
  auto close = [&](int first, int last) {
    const int n = last - first + 1;
    if (n < p.min_dots) return;
    EmissionBand b;
    b.first_row_px = rows[order[first]];
    b.last_row_px = rows[order[last]];
    b.dots = n;
    b.first_dot = first;
    const double top = g.row_offset_ns(b.first_row_px);
    const double bottom = g.row_offset_ns(b.last_row_px);
    const double margin = g.rolling_shutter ? noise_ns : 0.0;
    double earliest =
        static_cast<double>(ts) + bottom - static_cast<double>(e + p.max_pulse_ns) - margin;
    double latest = static_cast<double>(ts) + top + margin;
    if (earliest > latest) {
      // Taller than one pulse can light: at least one pulse in the union.
      b.several = true;
      earliest = static_cast<double>(ts) + top - static_cast<double>(e + p.max_pulse_ns) - margin;
      latest = static_cast<double>(ts) + bottom + margin;
    }
    b.earliest_ns = static_cast<int64_t>(std::floor(earliest));
    b.latest_ns = static_cast<int64_t>(std::ceil(latest));
    bands.push_back(b);
  };
  int first = 0;
  for (int i = 1; i <= static_cast<int>(order.size()); ++i) {
    if (i == static_cast<int>(order.size()) || rows[order[i]] - rows[order[i - 1]] > split_gap) {
      close(first, i - 1);
      first = i;
    }
  }
  if (order_out) *order_out = std::move(order);
  return bands;
}

}  // namespace pt::fw
