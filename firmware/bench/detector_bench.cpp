// pt_detector_bench: runs a detector over every frame of a capture folder and
// prints one JSON line per frame: {"frame", "ms", "dots": [[u, v, peak_snr, border], ...]}.
//
//   pt_detector_bench DIR [--detector ours|opencv] [--reps N] [--config FILE] [--opencv-k K]
//                     [--exact 1]
// --reps repeats each frame N times and reports the median time (ms, one core).
// --exact 1 (ours only) prints every Detection field at full precision (%.17g, round-trips):
// [u, v, intensity, peak, peak_snr, eccentricity, area, saturated, border], to compare runs.
// "opencv" is the paper's pipeline: CLAHE (clip 5, 40x40 px tiles), global
// threshold at mean + K * stddev of the normalised image (K = 3), 8-connected
// components with stats, intensity-weighted centroids on the input.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <string>
#include <vector>

#include "config.h"
#include "detector.h"
#include "sources/capture_folder.h"
#ifdef PT_HAVE_OPENCV
#include <opencv2/imgproc.hpp>
#endif

namespace {

using Clock = std::chrono::steady_clock;

struct Found {
  double u, v, snr;
  int border;  // the blob touches the image border (kDotImageBorder)
};

void print_exact(const std::vector<pt::fw::Detection>& dets) {
  for (std::size_t k = 0; k < dets.size(); ++k) {
    const pt::fw::Detection& d = dets[k];
    std::printf("%s[%.17g, %.17g, %.17g, %.17g, %.17g, %.17g, %d, %d, %d]", k ? ", " : "", d.u_px,
                d.v_px, d.intensity, d.peak, d.peak_snr, d.eccentricity, d.area_px,
                d.saturated ? 1 : 0, d.border ? 1 : 0);
  }
}

#ifdef PT_HAVE_OPENCV
// The paper's CLAHE pipeline as a reference.
void detect_opencv(const pt::fw::ImageView& im, double k, std::vector<Found>* out) {
  cv::Mat src;
  if (im.bit_depth == 8) {
    src = cv::Mat(im.height, im.width, CV_8UC1, const_cast<uint8_t*>(im.data), im.stride_bytes);
  } else {
    cv::Mat(im.height, im.width, CV_16UC1, const_cast<uint8_t*>(im.data), im.stride_bytes)
        .convertTo(src, CV_8UC1, 255.0 / im.full_scale);
  }
  static cv::Ptr<cv::CLAHE> clahe =
      cv::createCLAHE(5.0, cv::Size(std::max(1, im.width / 40), std::max(1, im.height / 40)));
  cv::Mat norm;
  clahe->apply(src, norm);
  cv::Scalar mean, stddev;
  cv::meanStdDev(norm, mean, stddev);
  cv::Mat mask;
  cv::threshold(norm, mask, mean[0] + k * stddev[0], 255, cv::THRESH_BINARY);
  cv::Mat labels, stats, centroids;
  const int n = cv::connectedComponentsWithStats(mask, labels, stats, centroids, 8, CV_32S);
  std::vector<double> sw(n, 0), sx(n, 0), sy(n, 0);
  for (int y = 0; y < im.height; ++y) {
    const int* l = labels.ptr<int>(y);
    const uint8_t* p = src.ptr<uint8_t>(y);
    for (int x = 0; x < im.width; ++x) {
      if (l[x] > 0) {
        sw[l[x]] += p[x];
        sx[l[x]] += p[x] * static_cast<double>(x);
        sy[l[x]] += p[x] * static_cast<double>(y);
      }
    }
  }
  for (int i = 1; i < n; ++i) {
    const int area = stats.at<int>(i, cv::CC_STAT_AREA);
    if (area < 1 || area > 400 || sw[i] <= 0) continue;
    const int x0 = stats.at<int>(i, cv::CC_STAT_LEFT), y0 = stats.at<int>(i, cv::CC_STAT_TOP);
    const bool border = x0 == 0 || y0 == 0 ||
                        x0 + stats.at<int>(i, cv::CC_STAT_WIDTH) == im.width ||
                        y0 + stats.at<int>(i, cv::CC_STAT_HEIGHT) == im.height;
    out->push_back({sx[i] / sw[i], sy[i] / sw[i], 0.0, border ? 1 : 0});
  }
}
#endif

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr,
                 "usage: pt_detector_bench DIR [--detector ours|opencv] [--reps N] "
                 "[--config FILE] [--opencv-k K] [--exact 1]\n");
    return 2;
  }
  std::string dir = argv[1], which = "ours", config;
  int reps = 5;
  double opencv_k = 3.0;
  bool exact = false;
  for (int i = 2; i + 1 < argc; i += 2) {
    const std::string a = argv[i];
    if (a == "--detector")
      which = argv[i + 1];
    else if (a == "--reps")
      reps = std::max(1, std::atoi(argv[i + 1]));
    else if (a == "--config")
      config = argv[i + 1];
    else if (a == "--opencv-k")
      opencv_k = std::atof(argv[i + 1]);
    else if (a == "--exact")
      exact = std::atoi(argv[i + 1]) != 0;
  }
  try {
    pt::fw::DetectorParams params;
    if (!config.empty()) params = pt::fw::load_config(config).detector;
    pt::fw::Detector detector(params);
    const auto folder = pt::fw::CaptureFolder::open(dir);
    std::vector<pt::fw::Detection> dets;
    for (std::size_t i = 0; i < folder.size(); ++i) {
      pt::fw::CapturedFrame f;
      try {
        f = folder.read(i);
      } catch (const std::exception& e) {
        std::fprintf(stderr, "skipping: %s\n", e.what());
        continue;
      }
      const pt::fw::ImageView view = f.image.view();
      std::vector<double> ms;
      std::vector<Found> found;
      for (int r = 0; r < reps; ++r) {
        found.clear();
        const auto t0 = Clock::now();
        if (which == "ours") {
          detector.detect(view, &dets);
          for (const auto& d : dets)
            found.push_back({d.u_px, d.v_px, d.peak_snr, d.border ? 1 : 0});
#ifdef PT_HAVE_OPENCV
        } else if (which == "opencv") {
          detect_opencv(view, opencv_k, &found);
#endif
        } else {
          std::fprintf(stderr, "unknown or unavailable detector '%s'\n", which.c_str());
          return 2;
        }
        ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
      }
      std::nth_element(ms.begin(), ms.begin() + ms.size() / 2, ms.end());
      std::printf("{\"frame\": \"%s\", \"ms\": %.4f, \"dots\": [", f.name.c_str(),
                  ms[ms.size() / 2]);
      if (exact && which == "ours") {
        print_exact(dets);
      } else {
        for (std::size_t k = 0; k < found.size(); ++k) {
          std::printf("%s[%.4f, %.4f, %.2f, %d]", k ? ", " : "", found[k].u, found[k].v,
                      found[k].snr, found[k].border);
        }
      }
      std::printf("]}\n");
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "pt_detector_bench: %s\n", e.what());
    return 1;
  }
  return 0;
}
