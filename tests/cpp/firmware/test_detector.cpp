// Dot detector on synthetic frames, with OpenCV (CLAHE + threshold +
// connectedComponentsWithStats, the paper's pipeline) as the reference.
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "detector.h"
#include "test_helpers.h"

namespace pt::fw {
namespace {

using test::TrueDot;

std::vector<TrueDot> grid_dots(double amplitude, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> jitter(-0.5, 0.5);
  std::vector<TrueDot> dots;
  for (int j = 0; j < 8; ++j) {
    for (int i = 0; i < 14; ++i) {
      dots.push_back({25.0 + i * 43.0 + jitter(rng), 22.0 + j * 42.0 + jitter(rng), amplitude});
    }
  }
  return dots;
}

ImageView view_of(const cv::Mat& m, uint32_t full_scale) {
  return ImageView{m.data,    m.cols, m.rows, static_cast<int>(m.step), m.depth() == CV_8U ? 8 : 16,
                   full_scale};
}

// Matches detections to truth within 1 px: (found, false positives, centroid RMS).
struct Score {
  int found = 0, false_pos = 0;
  double rms = 0;
};
Score score(const std::vector<TrueDot>& truth, const std::vector<Detection>& det) {
  Score s;
  double se = 0;
  std::vector<bool> used(det.size(), false);
  for (const TrueDot& t : truth) {
    int best = -1;
    double bd = 1.0;
    for (std::size_t k = 0; k < det.size(); ++k) {
      const double d = std::hypot(det[k].u_px - t.u, det[k].v_px - t.v);
      if (d < bd) bd = d, best = static_cast<int>(k);
    }
    if (best >= 0) {
      ++s.found;
      used[best] = true;
      se += bd * bd;
    }
  }
  for (bool u : used) s.false_pos += !u;
  s.rms = s.found ? std::sqrt(se / s.found) : 0;
  return s;
}

TEST(Detector, FindsDotsAcrossABackgroundStepWithSubpixelCentroids) {
  const auto truth = grid_dots(40, 1);
  // Background 10 DN left, 35 DN right (the edge of a table), noise 1.5 DN.
  const cv::Mat im = test::render_dots(640, 360, truth, 0.8, 10, 35, 322, 1.5, 7);
  Detector det;
  std::vector<Detection> out;
  det.detect(view_of(im, 255), &out);
  const Score s = score(truth, out);
  EXPECT_EQ(s.found, static_cast<int>(truth.size()));
  EXPECT_EQ(s.false_pos, 0);
  EXPECT_LT(s.rms, 0.1);  // peak SNR ~27
  for (const Detection& d : out) {
    EXPECT_FALSE(d.saturated);
    EXPECT_GT(d.peak_snr, 10);
    EXPECT_GT(d.intensity, 40);  // ~ 2 pi sigma^2 A = 160 DN
  }
}

TEST(Detector, AgreesWithTheOpenCvClaheReferenceOnBrightDots) {
  const auto truth = grid_dots(60, 2);
  const cv::Mat im = test::render_dots(640, 360, truth, 0.9, 12, 12, 0, 1.0, 8);
  // Reference: CLAHE clip 5 with 40x40 px tiles, threshold, connected components with stats.
  cv::Mat norm, mask, labels, stats, centroids;
  cv::createCLAHE(5.0, cv::Size(16, 9))->apply(im, norm);
  cv::Scalar mean, sd;
  cv::meanStdDev(norm, mean, sd);
  cv::threshold(norm, mask, mean[0] + 6 * sd[0], 255, cv::THRESH_BINARY);
  const int n = cv::connectedComponentsWithStats(mask, labels, stats, centroids, 8, CV_32S);
  std::vector<cv::Point2d> ref;
  for (int i = 1; i < n; ++i) {
    double sw = 0, sx = 0, sy = 0;
    const int x0 = stats.at<int>(i, cv::CC_STAT_LEFT), y0 = stats.at<int>(i, cv::CC_STAT_TOP);
    for (int y = y0 - 2; y <= y0 + stats.at<int>(i, cv::CC_STAT_HEIGHT) + 1; ++y) {
      for (int x = x0 - 2; x <= x0 + stats.at<int>(i, cv::CC_STAT_WIDTH) + 1; ++x) {
        const double w = std::max(0.0, im.at<uint8_t>(y, x) - 12.0);
        sw += w, sx += w * x, sy += w * y;
      }
    }
    ref.emplace_back(sx / sw, sy / sw);
  }
  ASSERT_EQ(ref.size(), truth.size());
  Detector det;
  std::vector<Detection> out;
  det.detect(view_of(im, 255), &out);
  // Every reference dot is ours within 0.1 px; at most one faint extra blob
  // (a 6-sigma noise peak; the reference, thresholded far higher, has none).
  EXPECT_LE(out.size(), ref.size() + 1);
  for (const auto& r : ref) {
    double best = 1e9;
    for (const auto& d : out) best = std::min(best, std::hypot(d.u_px - r.x, d.v_px - r.y));
    EXPECT_LT(best, 0.1);
  }
}

TEST(Detector, SixteenBitFramesGiveTheSameDots) {
  const auto truth = grid_dots(30, 3);
  const cv::Mat im8 = test::render_dots(640, 360, truth, 0.8, 20, 20, 0, 1.2, 9);
  cv::Mat im16;
  im8.convertTo(im16, CV_16U, 256.0);
  Detector det;
  std::vector<Detection> a, b;
  det.detect(view_of(im8, 255), &a);
  det.detect(view_of(im16, 65535), &b);
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_NEAR(a[i].u_px, b[i].u_px, 1e-3);
    EXPECT_NEAR(a[i].v_px, b[i].v_px, 1e-3);
    EXPECT_NEAR(a[i].intensity, b[i].intensity, 0.05 * a[i].intensity);
  }
}

TEST(Detector, DarkFrameRemovesStaticBrightSpots) {
  // A static reflection present with and without the peer emitting.
  const std::vector<TrueDot> glint = {{100.3, 100.6, 80}};
  const cv::Mat dark = test::render_dots(320, 200, glint, 1.0, 15, 15, 0, 1.0, 1);
  std::vector<TrueDot> scene = glint;
  scene.push_back({200.2, 60.7, 50});
  const cv::Mat lit = test::render_dots(320, 200, scene, 1.0, 15, 15, 0, 1.0, 2);
  Detector det;
  std::vector<Detection> out;
  det.detect(view_of(lit, 255), &out);
  EXPECT_EQ(out.size(), 2u);
  det.set_dark_frame(view_of(dark, 255));
  det.detect(view_of(lit, 255), &out);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_NEAR(out[0].u_px, 200.2, 0.15);
  EXPECT_NEAR(out[0].v_px, 60.7, 0.15);
}

// The dark frame is subtracted from every pixel before anything else: with
// it, a frame gives exactly the detections (centroids, intensities, peaks) of
// the frame minus the dark frame plus the 16 DN pedestal, taken without it.
TEST(Detector, DarkFrameSubtractionEqualsSubtractingItFirst) {
  const std::vector<TrueDot> glint = {{100.3, 100.6, 80}};
  const cv::Mat dark = test::render_dots(320, 200, glint, 1.0, 15, 15, 0, 1.0, 5);
  std::vector<TrueDot> scene = glint;
  scene.push_back({200.2, 60.7, 50});
  scene.push_back({40.6, 150.1, 35});
  const cv::Mat lit = test::render_dots(320, 200, scene, 1.0, 15, 15, 0, 1.0, 6);
  cv::Mat diff;
  cv::subtract(lit, dark, diff, cv::noArray(), CV_16S);
  diff += 16;
  double lo = 0, hi = 0;
  cv::minMaxLoc(diff, &lo, &hi);
  ASSERT_GE(lo, 0);  // no clipping on either side
  ASSERT_LT(hi, 255);
  cv::Mat pre;
  diff.convertTo(pre, CV_8U);
  Detector with_dark, without;
  with_dark.set_dark_frame(view_of(dark, 255));
  std::vector<Detection> a, b;
  with_dark.detect(view_of(lit, 255), &a);
  without.detect(view_of(pre, 255), &b);
  ASSERT_EQ(a.size(), 2u);
  ASSERT_EQ(b.size(), a.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].u_px, b[i].u_px);
    EXPECT_EQ(a[i].v_px, b[i].v_px);
    EXPECT_EQ(a[i].intensity, b[i].intensity);
    EXPECT_EQ(a[i].peak, b[i].peak);
    EXPECT_EQ(a[i].peak_snr, b[i].peak_snr);
    EXPECT_EQ(a[i].area_px, b[i].area_px);
  }
}

TEST(Detector, FlagsSaturationAndBorderAndRejectsStreaks) {
  cv::Mat im = test::render_dots(320, 200, {{50, 50, 400}, {0.2, 120, 60}, {150, 150, 50}}, 1.0, 10,
                                 10, 0, 1.0, 3);
  // A long thin streak (a scratch catching the light).
  cv::line(im, {200, 40}, {260, 44}, cv::Scalar(120), 1);
  Detector det;
  std::vector<Detection> out;
  det.detect(view_of(im, 255), &out);
  ASSERT_EQ(out.size(), 3u);
  EXPECT_TRUE(out[0].saturated);
  EXPECT_TRUE(out[1].border);
  EXPECT_FALSE(out[2].saturated || out[2].border);
}

TEST(Detector, FixedThresholdInDn) {
  const cv::Mat im =
      test::render_dots(320, 200, {{60, 60, 30}, {200, 120, 120}}, 1.0, 10, 10, 0, 1.0, 4);
  DetectorParams p;
  p.threshold_dn = 50;  // only the bright dot's smoothed peak (~55 DN) clears it
  Detector det(p);
  std::vector<Detection> out;
  det.detect(view_of(im, 255), &out);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_NEAR(out[0].u_px, 200, 0.1);
}

// The background is a grey opening with a (2R + 1)^2 square: a flat square of
// that side is background (kept whole), one pixel narrower it is a blob, for
// every radius (window sizes that are and are not powers of two), including
// against the image border, where the window is clamped.
TEST(Detector, OpeningWindowIsExactlyTwoRadiiPlusOne) {
  for (int r : {1, 2, 3, 4, 5, 7, 8, 11, 15}) {
    const int k = 2 * r + 1;
    cv::Mat im(200, 400, CV_8U, cv::Scalar(20));
    im(cv::Rect(40, 60, k, k)).setTo(90);            // as wide as the window: background
    im(cv::Rect(200, 60, k - 1, k - 1)).setTo(90);   // narrower: a blob
    im(cv::Rect(400 - k, 200 - k, k, k)).setTo(90);  // in the corner, clamped window
    DetectorParams p;
    p.smooth = 0;
    p.background_radius = r;
    p.max_area_px = 4000;
    p.tile_px = 128;  // the squares cover little of a tile (its median stays background)
    Detector det(p);
    std::vector<Detection> out;
    det.detect(view_of(im, 255), &out);
    ASSERT_EQ(out.size(), 1u) << "R " << r;
    EXPECT_NEAR(out[0].u_px, 200 + (k - 2) / 2.0, 1e-9) << "R " << r;
    EXPECT_NEAR(out[0].v_px, 60 + (k - 2) / 2.0, 1e-9) << "R " << r;
    EXPECT_EQ(out[0].area_px, (k - 1) * (k - 1)) << "R " << r;
  }
}

TEST(Detector, RejectsBadInputAndParameters) {
  Detector det;
  std::vector<Detection> out;
  EXPECT_THROW(det.detect(ImageView{}, &out), std::invalid_argument);
  DetectorParams p;
  p.tile_px = 2;
  EXPECT_THROW(Detector{p}, std::invalid_argument);
  p = {};
  p.max_area_px = 0;
  EXPECT_THROW(Detector{p}, std::invalid_argument);
  // A flat frame has no dots (and no division by a zero noise estimate).
  cv::Mat flat(90, 160, CV_8U, cv::Scalar(7));
  det.detect(view_of(flat, 255), &out);
  EXPECT_TRUE(out.empty());
}

}  // namespace
}  // namespace pt::fw
