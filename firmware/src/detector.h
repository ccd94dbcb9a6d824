// Detector: finds the peer's IR dots in one monochrome frame.
//
// Input: an 8- or 16-bit ImageView (any full scale), optionally a dark frame
// (same size, taken with no peer emitting) that is subtracted first.
// Output: one Detection per dot, pixel coordinates with pixel centres at
// integers, in raster order of the dots' first rows.
//
// Stages (all written here; OpenCV serves as the reference in tests/bench),
// in the order detect() runs them, with the function of each:
//  1. dark-frame subtraction (optional; filter(), load_row());
//  2. detection image S: a 3x3 binomial (sigma 0.7 px, close to the matched
//     filter for the simulator's 0.6 px PSF) or 3x3 / 5x5 box mean (filter(),
//     sum_row() into a ring of rows, smooth_row());
//  3. contrast normalisation: background B = grey opening of S with a
//     (2 background_radius + 1)^2 square (removes everything dot-sized, keeps
//     surface edges and shading), then box-smoothed (background_smooth) so
//     its own noise does not add to the residual (open_row(), smooth_background());
//     on a coarse grid of tiles (tile_px) the residual R = S - B gets a robust
//     offset (median) and noise (3-sigma clipped standard deviation), bilinearly
//     interpolated between tile centres. This replaces the paper's CLAHE (clip 5, 40x40 tiles):
//     thresholding in units of local noise is what CLAHE approximated, and
//     the opening follows the table edge where tiles cannot (tile_statistics():
//     sample_tiles(), bisect_medians(), clip_noise(), store_tiles(),
//     interpolate_thresholds());
//  4. threshold: R > offset + threshold_sigma * local noise (label());
//  5. connected components (8-connected, run-length union-find) with
//     intensity moments of the background-subtracted input (label(), measure_blobs());
//  6. filters: area, eccentricity (from second moments), peak SNR;
//  7. intensity-weighted sub-pixel centroid (emit_detections()); then at most
//     max_dots, the strongest (keep_strongest()).
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "image.h"
#include "row_ring.h"

namespace pt::fw {

struct DetectorParams {
  int tile_px = 32;              // background/noise grid cell, pixels (>= 8)
  int smooth = 3;                // detection image: 3 binomial 3x3, 1 box 3x3, 2 box 5x5, 0 none
  int background_radius = 3;     // half-size of the opening's square, pixels (> dot radius)
  int background_smooth = 0;     // box radius smoothing the opening (its noise), 0 = none
  double threshold_sigma = 6.0;  // threshold over background, in residual noise sigmas
  double threshold_dn = 0;       // > 0: fixed threshold over background instead, 8-bit DN
  double min_peak_snr = 0.0;     // reject blobs whose raw peak / raw noise is below this
  int min_area_px = 1;           // blob area limits, pixels of the thresholded mask
  int max_area_px = 400;
  double max_eccentricity = 0.95;  // sqrt(1 - lambda_min / lambda_max); applied from 6 px up
  double noise_floor_dn = 0.05;    // lower bound of the residual noise sigma, DN on the 8-bit scale
  int max_dots = 2048;             // keep at most this many (strongest first when cut)
};

struct Detection {
  double u_px = 0;          // intensity-weighted centroid, image x
  double v_px = 0;          // image y
  double intensity = 0;     // sum of (pixel - background) over the blob, DN on the 8-bit scale
  double peak = 0;          // brightest (pixel - background), DN on the 8-bit scale
  double peak_snr = 0;      // peak / local noise sigma of the residual R
  double eccentricity = 0;  // 0 = round
  int area_px = 0;
  bool saturated = false;  // some pixel reached full scale
  bool border = false;     // the blob touches the image border
};

class Detector {
 public:
  explicit Detector(const DetectorParams& params = {});
  const DetectorParams& params() const { return params_; }

  // Sets a frame with no peer emitting, subtracted from every frame of its
  // size; throws std::invalid_argument on an invalid image.
  void set_dark_frame(const ImageView& dark);
  void clear_dark_frame() { dark_.clear(); }

  // Detects dots in `image`. Throws std::invalid_argument on an invalid view.
  // *truncated (optional) is set when more than max_dots were found.
  void detect(const ImageView& image, std::vector<Detection>* out, bool* truncated = nullptr);

 private:
  // Stages of detect(), in order (numbers as in the list above).
  void prepare(const ImageView& image);        // frame size, tile weights, scales, dark frame
  void filter(const ImageView& image);         // 1-3: S and its opening B, one sweep down
  void smooth_background();                    // 3: B = its box mean (background_smooth)
  void tile_statistics();                      // 3: offset, noise, threshold per tile
  void label();                                // 4-5: threshold mask, runs, union-find
  void measure_blobs(const ImageView& image);  // 5: intensity moments per component
  void emit_detections(std::vector<Detection>* out) const;  // 6-7: filters, centroids
  void keep_strongest(std::vector<Detection>* out, bool* truncated) const;

  // Rows of filter(), each a few rows behind the one it reads (inlined into the
  // stages' pixel loops, so they are built for each of their targets).
  inline void load_row(const ImageView& image, int y);    // row_u12_ = input row y
  inline void sum_row(const ImageView& image, int y);     // horizontal sums of row y
  inline void smooth_row(const ImageView& image, int y);  // S row y
  template <typename Extremum>
  inline void open_row(int y, const Extremum& ext);  // opened_ row y (B before its columns)
  // Steps of tile_statistics() over one tile row.
  inline void sample_tiles(int ty);      // samples, their moments and the median's bracket
  inline void bisect_medians();          // median of every tile of the row
  inline void clip_noise();              // 3-sigma clipped standard deviation, twice
  inline void store_tiles(int ty);       // tile_bg_, tile_sigma_, tile_thr_
  inline void interpolate_thresholds();  // thr_q_ from tile_thr_
  // Working value of input pixel (x, y) whose raw value is `raw`: u12, minus
  // dark (+ pedestal) when dark_on_.
  int u12_at(uint32_t raw, int bit_depth, int x, int y) const;
  // Value of tile row ty at column x, interpolated between tile centres.
  float along_x(const std::vector<float>& tiles, int ty, int x) const;
  int find(int i);

  struct Run {
    int y, x0, x1;  // inclusive
    int parent;
  };
  // Sums over one connected component (moments of pixel - background > 0).
  struct Blob {
    double sw = 0, swx = 0, swy = 0, swxx = 0, swyy = 0, swxy = 0;
    int area = 0;
    int first_y = 0, first_x = 0;
    float peak = 0, peak_sigma = 1;
    bool saturated = false, border = false, used = false;
  };
  // How tile_statistics() samples a tile (fixed per frame size and tile_px).
  struct TileSampling {
    std::size_t cap = 0;    // most samples of one tile
    bool on_grid = false;   // every tile samples the same column grid
    int grid_columns = 0;   // columns of that grid over the frame
    int tile_columns = 0;   // grid columns per tile
    float floor_sigma = 0;  // noise floor, S units
  };

  DetectorParams params_;
  int width_ = 0, height_ = 0;
  // Working scale: 12-bit units (u12): 8-bit input << 4, 16-bit input >> 4.
  // S and B are in 1/16 u12 (the binomial weights sum to 16), so uint16 holds them.
  float scale8_ = 1.0f;         // 8-bit DN per u12
  std::vector<uint16_t> dark_;  // u12
  int dark_w_ = 0, dark_h_ = 0;
  int dark_bits_ = 0;
  bool dark_on_ = false;                         // the dark frame fits this frame
  std::vector<uint16_t> row_u12_;                // one input row (minus dark + pedestal), u12
  RowRing<uint16_t> sums_;                       // horizontal-sum rows of the smoothing
  int summed_rows_ = 0;                          // first input row not yet in sums_
  std::vector<uint16_t> smooth_;                 // detection image S, u12 / 16
  std::vector<uint16_t> back_;                   // opening of S, u12 / 16
  std::vector<uint16_t> ext_a_, ext_b_, ext_c_;  // padded rows of the opening's row pass
  RowRing<uint16_t> opened_;                     // 2R + 1 rows, eroded and row-dilated
  std::vector<uint16_t> tmp_;                    // background_smooth scratch (whole image)
  std::vector<uint32_t> box_;                    // its running sums (one padded row)
  std::vector<uint8_t> mask_;  // one row of the threshold mask, 32 zero bytes of padding
  std::vector<int> words_;     // first pixels of its 8-pixel words that have set pixels
  // Tile grid: per-tile background offset, threshold and noise, interpolation weights.
  int gx_ = 0, gy_ = 0;
  TileSampling sampling_;
  std::vector<float> tile_bg_, tile_thr_, tile_sigma_;
  std::vector<int> col_i0_, col_i1_;
  std::vector<float> col_w_;
  std::vector<int> col_span_;  // first columns of the spans of equal col_i0_, col_i1_; then width
  std::vector<int> row_i0_, row_i1_;
  std::vector<float> row_w_;
  // Threshold per tile row, interpolated along x, rounded down, S units.
  std::vector<int32_t> thr_q_;
  std::vector<int16_t> pre_;  // label() prefilter bound for one pair of tile rows, S / 2 units
  // Statistics of one tile of the row being fitted.
  struct TileFit {
    std::size_t first;  // index of its first sample in samples_ and squares_
    int n;              // samples
    int32_t lo, hi;     // least and greatest sample
    int64_t s1;         // sum of the samples
    uint64_t s2;        // sum of their squares
    int32_t v0;         // the first; all are v0 + 2^step k for integers k
    int step;
    int32_t below, at;  // median bracket in k: count(<= below) <= n / 2 < count(<= at)
    int32_t median;
    double centre, sd;  // mean (then median, clipped mean) and standard deviation
    bool clipped;       // clipping stopped: fewer than 2 samples left
  };
  std::vector<int32_t> samples_;   // S - B at the sample pixels, per tile of one tile row
  std::vector<uint32_t> squares_;  // their squares
  std::vector<TileFit> fits_;      // per tile of that row
  std::vector<Run> runs_;
  std::vector<Blob> blobs_;  // per run; used at the root run of each component
};

}  // namespace pt::fw
