#include "detector.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <numeric>
#include <stdexcept>
#include <string>

#include "config.h"

// The pixel loops are written to auto-vectorise. On x86-64 they are also built
// for AVX2 (unsigned 16-bit min/max and 32-bit multiplies in one instruction,
// which baseline SSE2 lacks), picked at load time on CPUs that have it.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define PT_PIXEL_LOOPS __attribute__((target_clones("avx2", "default")))
// Lambdas of those functions, always inlined so they are built for each clone's target.
#define PT_INLINE __attribute__((always_inline))
#else
#define PT_PIXEL_LOOPS
#define PT_INLINE
#endif
// Unrolls a pixel loop (after vectorisation): fewer loop-control instructions per pixel.
#if defined(__GNUC__)
#define PT_UNROLL _Pragma("GCC unroll 4")
#else
#define PT_UNROLL
#endif

namespace pt::fw {
namespace {

// Tile centre positions along one axis and, per pixel, the two tiles and weight.
void axis_weights(int n, int tile, std::vector<int>* i0, std::vector<int>* i1,
                  std::vector<float>* w) {
  const int tiles = (n + tile - 1) / tile;
  std::vector<float> centre(tiles);
  for (int t = 0; t < tiles; ++t) {
    const int a = t * tile, b = std::min(n, (t + 1) * tile) - 1;
    centre[t] = 0.5f * static_cast<float>(a + b);
  }
  i0->resize(n);
  i1->resize(n);
  w->resize(n);
  int t = 0;
  for (int p = 0; p < n; ++p) {
    const float fp = static_cast<float>(p);
    while (t + 1 < tiles && centre[t + 1] <= fp) ++t;
    if (fp <= centre[0]) {
      (*i0)[p] = (*i1)[p] = 0;
      (*w)[p] = 0;
    } else if (t + 1 >= tiles) {
      (*i0)[p] = (*i1)[p] = tiles - 1;
      (*w)[p] = 0;
    } else {
      (*i0)[p] = t;
      (*i1)[p] = t + 1;
      (*w)[p] = (fp - centre[t]) / (centre[t + 1] - centre[t]);
    }
  }
}

}  // namespace

Detector::Detector(const DetectorParams& params) : params_(params) {
  // One set of limits: the config table's (config.cpp), as for files and host Configs.
  std::string error;
  if (!check_detector_params(params_, &error)) throw std::invalid_argument(error);
  if (params_.max_dots < 1) throw std::invalid_argument("detector: max_dots must be >= 1");
}

namespace {
constexpr int kDarkPedestal = 256;  // u12 added after dark subtraction so noise stays >= 0

inline uint16_t to_u12(uint32_t v, int bits) {
  return static_cast<uint16_t>(bits == 8 ? v << 4 : v >> 4);
}
}  // namespace

void Detector::set_dark_frame(const ImageView& dark) {
  if (!dark.valid()) throw std::invalid_argument("detector: invalid dark frame");
  dark_w_ = dark.width;
  dark_h_ = dark.height;
  dark_bits_ = dark.bit_depth;
  dark_.resize(static_cast<std::size_t>(dark_w_) * dark_h_);
  for (int y = 0; y < dark_h_; ++y) {
    for (int x = 0; x < dark_w_; ++x) {
      dark_[static_cast<std::size_t>(y) * dark_w_ + x] = to_u12(dark.at(x, y), dark.bit_depth);
    }
  }
}

inline int Detector::u12_at(uint32_t raw, int bit_depth, int x, int y) const {
  const int v = to_u12(raw, bit_depth);
  if (!dark_on_) return v;
  return std::clamp(v - dark_[static_cast<std::size_t>(y) * width_ + x] + kDarkPedestal, 0, 4095);
}

namespace {

// Running extremum over k = 2r + 1 samples of a padded row, by doubling:
// e_2p[i] = ext(e_p[i], e_p[i + p]) spans 2p samples, and k samples are
// ext(e_p[i], e_p[i + k - p]) for the largest p <= k, so ~log2(k) + 1
// operations per pixel whatever r is.
struct RunningExtremum {
  int w = 0, r = 0, k = 1, p_max = 1, len = 0;  // len: padded row, r replicated samples each side

  RunningExtremum(int width, int radius) : w(width), r(radius), k(2 * radius + 1) {
    while (2 * p_max <= k) p_max *= 2;
    len = w + 2 * r;
  }

  // Extremum of the padded row in `a` (its middle w samples set) into dst[0..w);
  // b is scratch of the same size, dst is neither. The last level is not
  // stored: each of its two samples is two of the level before.
  template <typename Ext>
  PT_INLINE void row(uint16_t* a, uint16_t* b, uint16_t* __restrict dst, Ext ext) const {
    std::fill(a, a + r, a[r]);
    std::fill(a + r + w, a + len, a[r + w - 1]);
    const int half = p_max / 2;
    int span = len;  // valid samples of the current level
    for (int p = 1; p < half; p *= 2) {
      span -= p;
      uint16_t* __restrict o = b;
      const uint16_t* __restrict q = a;
      PT_UNROLL
      for (int i = 0; i < span; ++i) o[i] = ext(q[i], q[i + p]);
      std::swap(a, b);
    }
    const uint16_t* __restrict q = a;
    const uint16_t* __restrict q2 = a + (k - p_max);
    PT_UNROLL
    for (int x = 0; x < w; ++x) {
      dst[x] = ext(ext(q[x], q[x + half]), ext(q2[x], q2[x + half]));
    }
  }

  // dst = extremum of the rows of `img` within r of row y, three pairs of rows a pass.
  template <typename Ext>
  PT_INLINE void column(const RowSpan<uint16_t>& img, int y, uint16_t* __restrict dst,
                        Ext ext) const {
    for (int i = 1; i <= r; i += 3) {
      const uint16_t* __restrict a0 = img.row(y - i);
      const uint16_t* __restrict a1 = img.row(y + i);
      const uint16_t* __restrict b0 = img.row(y - std::min(i + 1, r));
      const uint16_t* __restrict b1 = img.row(y + std::min(i + 1, r));
      const uint16_t* __restrict c0 = img.row(y - std::min(i + 2, r));
      const uint16_t* __restrict c1 = img.row(y + std::min(i + 2, r));
      const uint16_t* __restrict e = img.row(y);
      if (i == 1) {
        PT_UNROLL
        for (int x = 0; x < w; ++x) {
          dst[x] = ext(ext(e[x], ext(a0[x], a1[x])), ext(ext(b0[x], b1[x]), ext(c0[x], c1[x])));
        }
      } else {
        PT_UNROLL
        for (int x = 0; x < w; ++x) {
          dst[x] = ext(ext(dst[x], ext(a0[x], a1[x])), ext(ext(b0[x], b1[x]), ext(c0[x], c1[x])));
        }
      }
    }
  }
};

struct Lower {
  PT_INLINE uint16_t operator()(uint16_t p, uint16_t q) const { return std::min(p, q); }
};
struct Upper {
  PT_INLINE uint16_t operator()(uint16_t p, uint16_t q) const { return std::max(p, q); }
};

// Horizontal radius of the detection image's kernel for `smooth` (0 none, 1 and 3: 3x3, 2: 5x5).
inline int smoothing_radius(int smooth) { return smooth == 0 ? 0 : smooth == 2 ? 2 : 1; }

}  // namespace

PT_INLINE inline void Detector::load_row(const ImageView& im, int y) {
  const int w = width_;
  uint16_t* __restrict out = row_u12_.data();
  const uint8_t* row = im.data + static_cast<std::size_t>(y) * im.stride_bytes;
  if (im.bit_depth == 8) {
    PT_UNROLL
    for (int x = 0; x < w; ++x) out[x] = static_cast<uint16_t>(row[x] << 4);
  } else {
    const auto* r16 = reinterpret_cast<const uint16_t*>(row);
    PT_UNROLL
    for (int x = 0; x < w; ++x) out[x] = static_cast<uint16_t>(r16[x] >> 4);
  }
  if (dark_on_) {
    const uint16_t* __restrict d = &dark_[static_cast<std::size_t>(y) * w];
    PT_UNROLL
    for (int x = 0; x < w; ++x) {
      const int v = static_cast<int>(out[x]) - d[x] + kDarkPedestal;
      out[x] = static_cast<uint16_t>(std::clamp(v, 0, 4095));
    }
  }
}

// Horizontal sums of input row y (no normalisation yet): binomial weights 1 2 1
// (sum 4), box all 1. Sums stay below 65536: binomial <= 4 * 4095, box <= 5 * 4095.
PT_INLINE inline void Detector::sum_row(const ImageView& im, int y) {
  const int w = width_, mode = params_.smooth, rs = smoothing_radius(mode);
  load_row(im, y);
  const uint16_t* __restrict in = row_u12_.data();
  uint16_t* __restrict out = sums_.row(y);
  auto at = [&](int x) { return static_cast<int>(in[std::clamp(x, 0, w - 1)]); };
  auto edge = [&](int x) {
    int acc = 0;
    if (mode == 3)
      acc = at(x - 1) + 2 * at(x) + at(x + 1);
    else
      for (int i = -rs; i <= rs; ++i) acc += at(x + i);
    return acc;
  };
  if (mode == 3) {
    PT_UNROLL
    for (int x = 1; x < w - 1; ++x) {
      out[x] = static_cast<uint16_t>(in[x - 1] + 2 * in[x] + in[x + 1]);
    }
  } else if (rs == 1) {
    PT_UNROLL
    for (int x = 1; x < w - 1; ++x) out[x] = static_cast<uint16_t>(in[x - 1] + in[x] + in[x + 1]);
  } else {
    PT_UNROLL
    for (int x = 2; x < w - 2; ++x) {
      out[x] = static_cast<uint16_t>(in[x - 2] + in[x - 1] + in[x] + in[x + 1] + in[x + 2]);
    }
  }
  for (int x = 0; x < std::min(rs, w); ++x) out[x] = static_cast<uint16_t>(edge(x));
  for (int x = std::max(rs, w - rs); x < w; ++x) out[x] = static_cast<uint16_t>(edge(x));
}

// S row y = K (x) K * work with integer weights summing to 16 (S in u12 / 16):
//   binomial 3x3: [1 2 1] x [1 2 1]; box 3x3: [1 1 1] x [1 1 1] * 16/9 (rounded);
//   box 5x5: [1 1 1 1 1]^2 * 16/25; none: 16 * work.
PT_INLINE inline void Detector::smooth_row(const ImageView& im, int y) {
  const int w = width_, h = height_, mode = params_.smooth, rs = smoothing_radius(mode);
  uint16_t* __restrict out = &smooth_[static_cast<std::size_t>(y) * w];
  if (mode == 0) {
    load_row(im, y);
    const uint16_t* __restrict in = row_u12_.data();
    PT_UNROLL
    for (int x = 0; x < w; ++x) out[x] = static_cast<uint16_t>(in[x] << 4);
    return;
  }
  for (const int last = std::min(h - 1, y + rs); summed_rows_ <= last;) sum_row(im, summed_rows_++);
  // Vertical pass and normalisation to a total weight of 16.
  const RowSpan<uint16_t> sums = sums_.span(h);
  const uint16_t* rows[5];
  for (int i = -rs; i <= rs; ++i) rows[i + rs] = sums.row(y + i);
  if (mode == 3) {  // weights total 16 already
    PT_UNROLL
    for (int x = 0; x < w; ++x) {
      out[x] = static_cast<uint16_t>(rows[0][x] + 2 * rows[1][x] + rows[2][x]);
    }
  } else if (rs == 1) {  // total 9 -> 16
    PT_UNROLL
    for (int x = 0; x < w; ++x) {
      const uint32_t acc = static_cast<uint32_t>(rows[0][x]) + rows[1][x] + rows[2][x];
      out[x] = static_cast<uint16_t>((acc * 16u + 4u) / 9u);
    }
  } else {  // total 25 -> 16
    PT_UNROLL
    for (int x = 0; x < w; ++x) {
      const uint32_t acc =
          static_cast<uint32_t>(rows[0][x]) + rows[1][x] + rows[2][x] + rows[3][x] + rows[4][x];
      out[x] = static_cast<uint16_t>((acc * 16u + 12u) / 25u);
    }
  }
}

// Row y of the opening before its column dilation: S eroded over columns (into
// a padded row), then eroded and dilated along the row, into opened_.
template <typename Extremum>
PT_INLINE inline void Detector::open_row(int y, const Extremum& ext) {
  const int r = ext.r;
  ext.column({smooth_.data(), width_, height_, 0}, y, ext_a_.data() + r, Lower{});
  ext.row(ext_a_.data(), ext_b_.data(), ext_c_.data() + r, Lower{});
  ext.row(ext_c_.data(), ext_b_.data(), opened_.row(y), Upper{});
}

// Stages 1-3 (dark frame, S, the opening B) in one sweep down the frame, each
// a few rows behind the one it reads, so the rows in reach stay in cache: input
// row -> u12 (minus dark) -> horizontal sums (a ring of rows) -> S row y; the
// opening's rows for row y - R; B row y - 2R. Only S and B are whole images.
// B = grey opening (erosion then dilation) of S with a square of side
// k = 2R + 1, borders replicated; each is separable and its two axes commute.
PT_PIXEL_LOOPS void Detector::filter(const ImageView& im) {
  const int w = width_, h = height_;
  const std::size_t n = static_cast<std::size_t>(w) * h;
  // 8 samples of padding: label() reads whole words of 8 pixels.
  smooth_.resize(n + 8);
  back_.resize(n + 8);
  row_u12_.resize(static_cast<std::size_t>(w));
  sums_.resize(2 * smoothing_radius(params_.smooth) + 1, w);
  summed_rows_ = 0;
  const RunningExtremum ext(w, params_.background_radius);
  const int r = ext.r;
  ext_a_.resize(static_cast<std::size_t>(ext.len));
  ext_b_.resize(ext_a_.size());
  ext_c_.resize(ext_a_.size());
  opened_.resize(ext.k, w);
  for (int y = 0; y < h + 2 * r; ++y) {
    if (y < h) smooth_row(im, y);
    if (y >= r && y - r < h) open_row(y - r, ext);
    if (y >= 2 * r) {
      ext.column(opened_.span(h), y - 2 * r, &back_[static_cast<std::size_t>(y - 2 * r) * w],
                 Upper{});
    }
  }
}

// Box mean of side 2b + 1 over the opening (rows, then columns; borders
// replicate) by running sums, each mean rounded as (sum + n2 / 2) / n2 in
// integers. That quotient is taken as (sum + n2 / 2 + 0.5) / n2 in double
// (vectorised): exact, as that value lies at least 0.5 / n2 from an integer
// and its rounding error is below 2^-36 (sums < 2^21).
PT_PIXEL_LOOPS void Detector::smooth_background() {
  const int w = width_;
  const std::size_t n = static_cast<std::size_t>(w) * height_;
  const int b = params_.background_smooth;
  tmp_.resize(n);
  box_.resize(static_cast<std::size_t>(w + 2 * b + 1));
  const uint32_t n2 = static_cast<uint32_t>(2 * b + 1);
  const double inv = 1.0 / n2, half = n2 / 2 + 0.5;
  auto mean = [&](uint32_t sum) PT_INLINE {
    return static_cast<uint16_t>(static_cast<int32_t>((static_cast<int32_t>(sum) + half) * inv));
  };
  uint32_t* __restrict box = box_.data();
  for (int y = 0; y < height_; ++y) {
    const uint16_t* __restrict src = &back_[static_cast<std::size_t>(y) * w];
    uint16_t* __restrict dst = &tmp_[static_cast<std::size_t>(y) * w];
    // Prefix sums of the row padded by b replicated samples each side.
    uint32_t acc = 0;
    box[0] = 0;
    for (int i = 1; i <= b; ++i) box[i] = acc += src[0];
    for (int x = 0; x < w; ++x) box[b + 1 + x] = acc += src[x];
    for (int i = b + 1 + w; i <= w + 2 * b; ++i) box[i] = acc += src[w - 1];
    PT_UNROLL
    for (int x = 0; x < w; ++x) dst[x] = mean(box[x + 2 * b + 1] - box[x]);
  }
  // Column sums over rows y - b .. y + b, moved down one row at a time.
  std::fill(box, box + w, 0u);
  for (int i = -b; i <= b; ++i) {
    const uint16_t* __restrict src =
        &tmp_[static_cast<std::size_t>(std::clamp(i, 0, height_ - 1)) * w];
    PT_UNROLL
    for (int x = 0; x < w; ++x) box[x] += src[x];
  }
  for (int y = 0; y < height_; ++y) {
    uint16_t* __restrict dst = &back_[static_cast<std::size_t>(y) * w];
    PT_UNROLL
    for (int x = 0; x < w; ++x) dst[x] = mean(box[x]);
    if (y + 1 == height_) break;
    const uint16_t* __restrict add =
        &tmp_[static_cast<std::size_t>(std::min(y + b + 1, height_ - 1)) * w];
    const uint16_t* __restrict sub = &tmp_[static_cast<std::size_t>(std::max(y - b, 0)) * w];
    PT_UNROLL
    for (int x = 0; x < w; ++x) box[x] += static_cast<uint32_t>(add[x]) - sub[x];
  }
}

namespace {

constexpr int kClipChunk = 1 << 15;  // samples per 32-bit partial sum of the clipped moments

// Number of v[0..n) that are <= c.
inline int count_le(const int32_t* __restrict v, int n, int32_t c) {
  int k = 0;
  PT_UNROLL
  for (int i = 0; i < n; ++i) k += v[i] <= c;
  return k;
}

}  // namespace

// Samples of every tile of tile row ty: S - B on every other row, every 4th
// column (staggered by 2); their sums, extremes, lattice step and the bracket
// in which their median lies.
PT_INLINE inline void Detector::sample_tiles(int ty) {
  const int t = params_.tile_px;
  const TileSampling g = sampling_;  // a copy: its fields stay in registers
  const int y0 = ty * t, y1 = std::min(height_, (ty + 1) * t);
  const int rows = (y1 - y0 + 1) / 2;  // sampled rows
  for (int y = y0; g.on_grid && y < y1; y += 2) {
    const uint16_t* __restrict sm = &smooth_[static_cast<std::size_t>(y) * width_];
    const uint16_t* __restrict bk = &back_[static_cast<std::size_t>(y) * width_];
    int32_t* __restrict col = &samples_[static_cast<std::size_t>((y - y0) / 2)];
    const int o = y & 2;
    PT_UNROLL
    for (int j = 0; j < g.grid_columns; ++j) {
      col[static_cast<std::size_t>(j) * rows] = static_cast<int32_t>(sm[o + 4 * j]) - bk[o + 4 * j];
    }
  }
  for (int tx = 0; tx < gx_; ++tx) {
    TileFit& f = fits_[tx];
    f.first = g.on_grid ? static_cast<std::size_t>(tx) * g.tile_columns * rows : tx * g.cap;
    int32_t* __restrict const smp = &samples_[f.first];
    uint32_t* __restrict const sq = &squares_[f.first];
    int n = 0;
    if (g.on_grid) {
      n = std::min(g.tile_columns, g.grid_columns - tx * g.tile_columns) * rows;
    } else {
      const int x1 = std::min(width_, (tx + 1) * t);
      for (int y = y0; y < y1; y += 2) {
        const int x0 = tx * t + (y & 2);
        const int cnt = std::max(0, (x1 - x0 + 3) / 4);
        const uint16_t* __restrict sm = &smooth_[static_cast<std::size_t>(y) * width_];
        const uint16_t* __restrict bk = &back_[static_cast<std::size_t>(y) * width_];
        for (int i = 0; i < cnt; ++i) {
          smp[n + i] = static_cast<int32_t>(sm[x0 + 4 * i]) - bk[x0 + 4 * i];
        }
        n += cnt;
      }
    }
    if (n == 0) smp[n++] = 0;
    // Sums of v and v^2, exact: |v| < 2^16, so v^2 fits uint32 (taken modulo
    // 2^32, which is exact) and the sums int64 / uint64.
    // Also the bits in which samples differ from the first (8-bit input
    // gives multiples of 16, its low 4 bits never do).
    const int32_t v0 = smp[0];
    int32_t lo = v0, hi = v0;
    int64_t s1 = 0;
    uint64_t s2 = 0;
    uint32_t differ = 0;
    PT_UNROLL
    for (int k = 0; k < n; ++k) {
      const int32_t v = smp[k];
      const uint32_t uv = static_cast<uint32_t>(v);
      sq[k] = uv * uv;
      lo = std::min(lo, v);
      hi = std::max(hi, v);
      s1 += v;
      s2 += sq[k];
      differ |= uv ^ static_cast<uint32_t>(v0);
    }
    f.n = n;
    f.lo = lo;
    f.hi = hi;
    f.s1 = s1;
    f.s2 = s2;
    f.centre = static_cast<double>(s1) / n;
    f.sd = std::sqrt(std::max(0.0, static_cast<double>(s2) / n - f.centre * f.centre));
    // The median lies within one standard deviation of the mean (one more
    // unit each side covers the rounding of centre and sd), on the lattice
    // v0 + 2^step k of all samples: bisection runs on k.
    const int32_t m_lo = std::max(lo, static_cast<int32_t>(std::floor(f.centre - f.sd)) - 1);
    const int32_t m_hi = std::min(hi, static_cast<int32_t>(std::ceil(f.centre + f.sd)) + 1);
    f.v0 = v0;
    f.step = 0;
    while (f.step < 16 && !((differ >> f.step) & 1u)) ++f.step;  // |v - v0| < 2^17
    f.below = (m_lo - 1 - v0) >> f.step;  // rounded down: v0 + 2^step below <= m_lo - 1
    f.at = -((v0 - m_hi) >> f.step);      // rounded up: v0 + 2^step at >= m_hi
    f.clipped = false;
  }
}

// Offset: the median (element of rank n / 2, what nth_element gives), the
// least c with more than n / 2 samples <= c, by bisection on c: each step one
// branch-free count over the tile (vectorised), all tiles of the row in turn
// so that their chains of dependent steps overlap.
PT_INLINE inline void Detector::bisect_medians() {
  for (bool open = true; open;) {
    open = false;
    for (int tx = 0; tx < gx_; ++tx) {
      TileFit& f = fits_[tx];
      if (f.at - f.below <= 1) continue;
      open = true;
      const int32_t mid = f.below + (f.at - f.below) / 2;
      if (count_le(&samples_[f.first], f.n, f.v0 + mid * (1 << f.step)) > f.n / 2) {
        f.at = mid;
      } else {
        f.below = mid;
      }
    }
  }
  for (int tx = 0; tx < gx_; ++tx) {
    TileFit& f = fits_[tx];
    f.median = f.v0 + f.at * (1 << f.step);
    f.centre = static_cast<float>(f.median);
  }
}

// Noise: standard deviation clipped at 3 sigma around the median, twice.
PT_INLINE inline void Detector::clip_noise() {
  for (int it = 0; it < 2; ++it) {
    for (int tx = 0; tx < gx_; ++tx) {
      TileFit& f = fits_[tx];
      if (f.clipped) continue;
      const int32_t* __restrict smp = &samples_[f.first];
      const uint32_t* __restrict sq = &squares_[f.first];
      const int clip_lo = static_cast<int>(std::ceil(f.centre - 3.0 * f.sd));
      const int clip_hi = static_cast<int>(std::floor(f.centre + 3.0 * f.sd));
      // No sample outside the clip range (most tiles): the sums are the tile's.
      const bool all_in = f.lo >= clip_lo && f.hi <= clip_hi;
      int64_t c1 = all_in ? f.s1 : 0;
      uint64_t c2 = all_in ? f.s2 : 0;
      int cnt = all_in ? f.n : 0;
      // In chunks whose sums fit 32-bit lanes: |v| and the 16-bit halves of v^2 are < 2^16.
      for (int k0 = 0; !all_in && k0 < f.n; k0 += kClipChunk) {
        int32_t a1 = 0, ac = 0;
        uint32_t a2_lo = 0, a2_hi = 0;
        PT_UNROLL
        for (int k = k0; k < std::min(f.n, k0 + kClipChunk); ++k) {
          const int32_t v = smp[k];
          const int32_t in = (v >= clip_lo) & (v <= clip_hi);
          const uint32_t keep = 0u - static_cast<uint32_t>(in);
          a1 += v & static_cast<int32_t>(keep);
          a2_lo += sq[k] & keep & 0xffffu;
          a2_hi += (sq[k] & keep) >> 16;
          ac += in;
        }
        c1 += a1;
        c2 += (static_cast<uint64_t>(a2_hi) << 16) + a2_lo;
        cnt += ac;
      }
      if (cnt < 2) {
        f.clipped = true;
        continue;
      }
      f.centre = static_cast<double>(c1) / cnt;
      f.sd = std::sqrt(std::max(0.0, static_cast<double>(c2) / cnt - f.centre * f.centre));
    }
  }
}

// Offset, noise (at least the floor) and threshold of every tile of tile row ty.
PT_INLINE inline void Detector::store_tiles(int ty) {
  const float floor_sigma = sampling_.floor_sigma;
  for (int tx = 0; tx < gx_; ++tx) {
    const TileFit& f = fits_[tx];
    const float median = static_cast<float>(f.median);
    const float sigma = std::max(static_cast<float>(f.sd), floor_sigma);
    const std::size_t i = static_cast<std::size_t>(ty) * gx_ + tx;
    tile_bg_[i] = median;
    tile_sigma_[i] = sigma;
    tile_thr_[i] = median + (params_.threshold_dn > 0
                                 ? static_cast<float>(params_.threshold_dn) / scale8_ * 16.0f
                                 : static_cast<float>(params_.threshold_sigma) * sigma);
  }
}

// The threshold interpolated along x once per tile row, rounded down (label()
// interpolates between tile rows); background and noise only where blobs are.
PT_INLINE inline void Detector::interpolate_thresholds() {
  thr_q_.resize(static_cast<std::size_t>(gy_) * width_ + 8);  // padded as S and B
  const float* __restrict cw = col_w_.data();
  for (int ty = 0; ty < gy_; ++ty) {
    const float* row = &tile_thr_[static_cast<std::size_t>(ty) * gx_];
    int32_t* __restrict q = &thr_q_[static_cast<std::size_t>(ty) * width_];
    // A span of columns between the same two tile centres at a time.
    for (std::size_t s = 0; s + 1 < col_span_.size(); ++s) {
      const int xa = col_span_[s], xb = col_span_[s + 1];
      const float a = row[col_i0_[xa]], b = row[col_i1_[xa]];
      PT_UNROLL
      for (int x = xa; x < xb; ++x) {
        const float thr = a + cw[x] * (b - a);  // as along_x()
        q[x] = static_cast<int32_t>(std::clamp(std::floor(thr), -65535.0f, 65535.0f));
      }
    }
  }
}

// Stage 3, the residual R = S - B per tile: a robust offset (median) and noise
// (clipped standard deviation), hence the threshold; a tile row at a time.
PT_PIXEL_LOOPS void Detector::tile_statistics() {
  tile_bg_.assign(static_cast<std::size_t>(gx_) * gy_, 0);
  tile_thr_.assign(tile_bg_.size(), 0);
  tile_sigma_.assign(tile_bg_.size(), 0);
  samples_.resize(sampling_.cap * gx_);
  squares_.resize(sampling_.cap * gx_);
  fits_.resize(static_cast<std::size_t>(gx_));
  for (int ty = 0; ty < gy_; ++ty) {
    sample_tiles(ty);
    bisect_medians();
    clip_noise();
    store_tiles(ty);
  }
  interpolate_thresholds();
}

inline float Detector::along_x(const std::vector<float>& tiles, int ty, int x) const {
  const std::size_t base = static_cast<std::size_t>(ty) * gx_;
  const float a = tiles[base + col_i0_[x]], b = tiles[base + col_i1_[x]];
  return a + col_w_[x] * (b - a);
}

int Detector::find(int i) {
  while (runs_[i].parent != i) {
    runs_[i].parent = runs_[runs_[i].parent].parent;
    i = runs_[i].parent;
  }
  return i;
}

PT_PIXEL_LOOPS void Detector::label() {
  runs_.clear();
  const int w = width_;
  mask_.assign(static_cast<std::size_t>(w) + 32, 0);
  words_.resize(static_cast<std::size_t>(w + 7) / 8);
  pre_.resize(static_cast<std::size_t>(w));
  int pre_i0 = -1, pre_i1 = -1;      // tile rows pre_ was made for
  int prev_begin = 0, prev_end = 0;  // runs of the previous row
  for (int y = 0; y < height_; ++y) {
    const float wy = row_w_[y];
    const uint16_t* __restrict sm = &smooth_[static_cast<std::size_t>(y) * w];
    const uint16_t* __restrict bk = &back_[static_cast<std::size_t>(y) * w];
    // Pixel is set when S - B > thr, i.e. S > B + floor(thr) (integers).
    const int32_t* __restrict qa = &thr_q_[static_cast<std::size_t>(row_i0_[y]) * w];
    const int32_t* __restrict qb = &thr_q_[static_cast<std::size_t>(row_i1_[y]) * w];
    const int wq = static_cast<int>(wy * 256.0f + 0.5f);  // 8-bit fixed-point weight
    // Prefilter in 16-bit lanes: S - B > thr >= t = min(qa, qb) (wq is in
    // [0, 256]) implies S/2 - B/2 (rounded down each) > floor(t / 2) - 1, the
    // bound in pre_, the same for all rows between these two tile rows.
    int16_t* __restrict pre = pre_.data();
    if (row_i0_[y] != pre_i0 || row_i1_[y] != pre_i1) {
      pre_i0 = row_i0_[y];
      pre_i1 = row_i1_[y];
      for (int x = 0; x < w; ++x) {
        pre[x] = static_cast<int16_t>(std::max((std::min(qa[x], qb[x]) >> 1) - 1, -32768));
      }
    }
    uint8_t* __restrict m = mask_.data();
    uint8_t row_any = 0;  // some pixel of the row passes the prefilter
    PT_UNROLL
    for (int x = 0; x < w; ++x) {
      const auto d = static_cast<int16_t>((sm[x] >> 1) - (bk[x] >> 1));
      m[x] = static_cast<uint8_t>(d > pre[x]);
      row_any |= m[x];
    }
    // The exact mask (1 = set; S <= 65535, so B + thr needs only its lower
    // clamp) in the 8-pixel words the prefilter left not all clear: most of a
    // frame is background, so a row the prefilter left all clear is skipped,
    // and 32 mask bytes at a time while they are all clear (the row is
    // zero-padded). Set pixels lie in the listed words only, so runs are
    // looked for there.
    int n_words = 0;
    for (int b0 = 0; row_any && b0 < w; b0 += 32) {
      uint64_t word[4];
      std::memcpy(word, m + b0, sizeof(word));
      if ((word[0] | word[1] | word[2] | word[3]) == 0) continue;
      for (int k = 0; k < 4; ++k) {
        if (word[k] == 0) continue;
        // A whole word (S, B and the thresholds are padded), cleared past the row's end.
        const int x0 = b0 + 8 * k;
        uint8_t exact[8];
        for (int i = 0; i < 8; ++i) {
          const int x = x0 + i;
          const int thr = qa[x] + (((qb[x] - qa[x]) * wq) >> 8);
          exact[i] = static_cast<uint8_t>(static_cast<int>(sm[x]) > std::max(bk[x] + thr, 0));
        }
        if (x0 + 8 > w) std::fill(exact + (w - x0), exact + 8, uint8_t{0});
        std::memcpy(m + x0, exact, sizeof(exact));
        uint64_t set;
        std::memcpy(&set, exact, sizeof(set));
        if (set) words_[n_words++] = x0;
      }
    }
    const int begin = static_cast<int>(runs_.size());
    int x = 0;
    for (int k = 0; k < n_words; ++k) {
      x = std::max(x, words_[k]);
      while (x < words_[k] + 8) {
        if (!m[x]) {
          ++x;
          continue;
        }
        const int x0 = x;
        while (m[x]) ++x;  // may run on into the next listed words
        const int id = static_cast<int>(runs_.size());
        runs_.push_back(Run{y, x0, x - 1, id});
      }
    }
    const int end = static_cast<int>(runs_.size());
    // 8-connectivity: runs overlap when [x0-1, x1+1] meets the other run.
    int p = prev_begin;
    for (int c = begin; c < end; ++c) {
      while (p < prev_end && runs_[p].x1 < runs_[c].x0 - 1) ++p;
      for (int q = p; q < prev_end && runs_[q].x0 <= runs_[c].x1 + 1; ++q) {
        const int a = find(q), b = find(c);
        if (a != b) runs_[std::max(a, b)].parent = std::min(a, b);
      }
    }
    prev_begin = begin;
    prev_end = end;
  }
}

// Per frame: the tile grid and its interpolation weights (when the frame size
// changes), the working scale, whether the dark frame applies, how tiles are sampled.
void Detector::prepare(const ImageView& image) {
  const int t = params_.tile_px;
  if (image.width != width_ || image.height != height_) {
    width_ = image.width;
    height_ = image.height;
    axis_weights(width_, t, &col_i0_, &col_i1_, &col_w_);
    axis_weights(height_, t, &row_i0_, &row_i1_, &row_w_);
    col_span_.clear();
    for (int x = 0; x < width_; ++x) {
      if (x == 0 || col_i0_[x] != col_i0_[x - 1] || col_i1_[x] != col_i1_[x - 1]) {
        col_span_.push_back(x);
      }
    }
    col_span_.push_back(width_);
  }
  const uint32_t full_scale = std::max<uint32_t>(image.full_scale, 1);
  // 8-bit DN per u12: input DN per u12 is 1/16 (8-bit) or 16 (16-bit).
  scale8_ = 255.0f / static_cast<float>(full_scale) * (image.bit_depth == 8 ? 1.0f / 16 : 16.0f);
  dark_on_ =
      !dark_.empty() && dark_w_ == width_ && dark_h_ == height_ && dark_bits_ == image.bit_depth;
  gx_ = (width_ + t - 1) / t;
  gy_ = (height_ + t - 1) / t;
  // Samples per tile: every other row, every 4th column (staggered by 2).
  sampling_.cap = static_cast<std::size_t>((t + 1) / 2) * ((t + 3) / 4) + 1;
  // With t a multiple of 4 every tile samples the same grid (even rows y,
  // columns x = (y & 2) + 4 j), and when both staggers reach the same last
  // column (width % 4 is 0 or 3) each grid column has a sample in every
  // sampled row: a tile row's samples are stored column by column, so each
  // tile's are contiguous where they are gathered (the statistics do not
  // depend on the order of a tile's samples).
  sampling_.on_grid = t % 4 == 0 && (width_ % 4 == 0 || width_ % 4 == 3);
  sampling_.grid_columns = (width_ + 3) / 4;
  sampling_.tile_columns = t / 4;
  sampling_.floor_sigma = static_cast<float>(params_.noise_floor_dn) / scale8_ * 16.0f;
}

// Stage 5's moments: per component (at its root run), the sums of the
// background-subtracted input over its pixels, its peak and the noise there.
void Detector::measure_blobs(const ImageView& image) {
  const uint32_t full_scale = std::max<uint32_t>(image.full_scale, 1);
  blobs_.assign(runs_.size(), Blob{});
  for (int i = 0; i < static_cast<int>(runs_.size()); ++i) {
    const Run& run = runs_[i];
    Blob& b = blobs_[find(i)];
    const int y = run.y;
    const float wy = row_w_[y];
    const int ta = row_i0_[y], tb = row_i1_[y];
    const uint16_t* bk = &back_[static_cast<std::size_t>(y) * width_];
    if (!b.used) {
      b.used = true;
      b.first_y = y;
      b.first_x = run.x0;
    }
    if (y == 0 || y == height_ - 1 || run.x0 == 0 || run.x1 == width_ - 1) b.border = true;
    for (int x = run.x0; x <= run.x1; ++x) {
      // Background under the dot, u12: (opening + residual offset) / 16.
      const float ba = along_x(tile_bg_, ta, x), bb = along_x(tile_bg_, tb, x);
      const float bg = (static_cast<float>(bk[x]) + ba + wy * (bb - ba)) * (1.0f / 16);
      const uint32_t raw = image.at(x, y);
      const float v = static_cast<float>(u12_at(raw, image.bit_depth, x, y)) - bg;
      if (v > b.peak) {
        const float sa = along_x(tile_sigma_, ta, x), sb = along_x(tile_sigma_, tb, x);
        b.peak = v;
        b.peak_sigma = (sa + wy * (sb - sa)) * (1.0f / 16);
      }
      if (raw >= full_scale) b.saturated = true;
      ++b.area;
      if (v <= 0) continue;
      const double dv = v, dx = x, dy = y;
      b.sw += dv;
      b.swx += dv * dx;
      b.swy += dv * dy;
      b.swxx += dv * dx * dx;
      b.swyy += dv * dy * dy;
      b.swxy += dv * dx * dy;
    }
  }
}

// Stages 6-7: area, peak SNR and eccentricity filters; intensity-weighted centroid.
void Detector::emit_detections(std::vector<Detection>* out) const {
  for (const Blob& b : blobs_) {
    if (!b.used || b.sw <= 0) continue;
    if (b.area < params_.min_area_px || b.area > params_.max_area_px) continue;
    const double snr = b.peak / std::max(b.peak_sigma, 1e-6f);
    if (snr < params_.min_peak_snr) continue;
    Detection d;
    d.u_px = b.swx / b.sw;
    d.v_px = b.swy / b.sw;
    const double cxx = std::max(0.0, b.swxx / b.sw - d.u_px * d.u_px);
    const double cyy = std::max(0.0, b.swyy / b.sw - d.v_px * d.v_px);
    const double cxy = b.swxy / b.sw - d.u_px * d.v_px;
    const double tr = cxx + cyy, det = cxx * cyy - cxy * cxy;
    const double disc = std::sqrt(std::max(0.0, tr * tr / 4 - det));
    const double l1 = tr / 2 + disc, l2 = std::max(0.0, tr / 2 - disc);
    d.eccentricity = l1 > 0 ? std::sqrt(std::max(0.0, 1.0 - l2 / l1)) : 0.0;
    if (b.area >= 6 && d.eccentricity > params_.max_eccentricity) continue;
    d.intensity = b.sw * scale8_;
    d.peak = b.peak * scale8_;
    d.peak_snr = snr;
    d.area_px = b.area;
    d.saturated = b.saturated;
    d.border = b.border;
    out->push_back(d);
  }
}

// At most max_dots, the strongest by intensity, still in raster order.
void Detector::keep_strongest(std::vector<Detection>* out, bool* truncated) const {
  if (static_cast<int>(out->size()) <= params_.max_dots) return;
  if (truncated) *truncated = true;
  std::vector<std::size_t> order(out->size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    return (*out)[a].intensity > (*out)[b].intensity;
  });
  order.resize(params_.max_dots);
  std::sort(order.begin(), order.end());
  std::vector<Detection> kept;
  kept.reserve(order.size());
  for (std::size_t i : order) kept.push_back((*out)[i]);
  out->swap(kept);
}

void Detector::detect(const ImageView& image, std::vector<Detection>* out, bool* truncated) {
  if (!image.valid()) throw std::invalid_argument("detector: invalid image");
  out->clear();
  if (truncated) *truncated = false;
  prepare(image);
  filter(image);                                           // steps 1-3: S and B
  if (params_.background_smooth > 0) smooth_background();  // step 3: B smoothed
  tile_statistics();                                       // step 3: offset, noise
  label();                                                 // steps 4-5: mask, components
  measure_blobs(image);                                    // step 5: moments
  emit_detections(out);                                    // steps 6-7
  keep_strongest(out, truncated);
}

}  // namespace pt::fw
