// Emission bands: which rows of a frame one emission lit, and when it fired.
//
// A rolling shutter exposes row r during [ts + r line - E, ts + r line) (see
// sensor_timing.h), so a short emitter pulse starting at t lights only the
// rows whose window holds it: a band of about E / line sensor rows. Sorted by
// row, the frame's dots fall into bands separated by gaps; every dot of a band
// bounds the pulse start: the band's first row says t < ts + r_first line,
// its last row t >= ts + r_last line - E - pulse. A band too tall for one
// emission holds several (a pulse train faster than the exposure, or two
// emitters close in time) and is marked so. A global shutter frame is one
// band: the pulse started inside [ts - E - pulse, ts).
//
// Splitting a band where the dots happen to be sparse only widens the
// bounds of its parts; it never makes them wrong.
#pragma once

#include <cstdint>
#include <vector>

#include "sensor_timing.h"

namespace pt::fw {

struct BandParams {
  int min_dots = 2;                  // fewer dots in a band: not an emission (noise, glints)
  double split_gap_fraction = 0.75;  // split at row gaps above this share of a band's height
  int64_t max_pulse_ns = 300'000;    // longest emitter pulse the bounds allow for
  double row_noise_px = 0.5;         // dot centroid row uncertainty, stream rows
};

struct EmissionBand {
  double first_row_px = 0;  // stream rows of the band's first and last dots
  double last_row_px = 0;
  int dots = 0;
  int64_t earliest_ns = 0;  // the (first) pulse started in [earliest_ns, latest_ns]
  int64_t latest_ns = 0;
  bool several = false;  // too tall for one emission: two or more pulses lit it
  int first_dot = 0;     // index range [first_dot, first_dot + dots) in row order
};

// A frame's time coverage: pulses starting in [first_ns, last_ns) light at
// least half of one band's rows on the sensor (rolling), or fall in the
// exposure (global).
struct FrameCoverage {
  int64_t first_ns = 0;
  int64_t last_ns = 0;
};

// Band height of one short pulse, stream rows.
double band_height_px(const SensorGeometry& geometry, int64_t exposure_ns);

FrameCoverage frame_coverage(const FrameMetadata& md, const SensorGeometry& geometry);

// Bands of the frame's dots (stream rows, any order). order_out (optional)
// receives the dot indices in row order, so first_dot indexes into it.
std::vector<EmissionBand> find_emission_bands(const FrameMetadata& md,
                                              const SensorGeometry& geometry,
                                              const std::vector<double>& dot_rows_px,
                                              const BandParams& params,
                                              std::vector<int>* order_out = nullptr);

}  // namespace pt::fw
