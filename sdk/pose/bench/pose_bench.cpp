// Micro-benchmark of the pose estimator on synthetic scenes (see
// synthetic_scene.h): yield, errors and time per frame of the full search and
// of refinement from a prior. Usage: pt_pose_bench [frames] [seed]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>
#include <vector>

#include "patterntrack/pose/pose_estimator.h"
#include "synthetic_scene.h"

namespace {
double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}
}  // namespace

int main(int argc, char** argv) {
  const int frames = argc > 1 ? std::atoi(argv[1]) : 300;
  const unsigned seed = argc > 2 ? static_cast<unsigned>(std::atoi(argv[2])) : 1u;
  const char* pat = std::getenv("PT_PATTERNS_DIR");
  const std::string dir = pat ? pat : PT_PATTERNS_DIR_DEFAULT;
  const pt::PatternModel model = pt::PatternModel::from_file(dir + "/iphone-lidar.json");
  pt::pose::EstimatorOptions opt;
  // Options from the environment, for tuning: PT_OPT="classes=8 quick=16 full=4 coarse=0.35".
  if (const char* env = std::getenv("PT_OPT")) {
    std::string spec(env);
    std::size_t pos = 0;
    while (pos < spec.size()) {
      const std::size_t end = std::min(spec.find(' ', pos), spec.size());
      const std::string kv = spec.substr(pos, end - pos);
      pos = end + 1;
      const std::size_t eq = kv.find('=');
      if (eq == std::string::npos) continue;
      const std::string k = kv.substr(0, eq);
      const double v = std::atof(kv.c_str() + eq + 1);
      if (k == "classes") opt.thorough.classes_expanded = static_cast<int>(v);
      if (k == "quick") opt.fast.quick_refine = static_cast<int>(v);
      if (k == "full") opt.fast.full_refine = static_cast<int>(v);
      if (k == "coarse") opt.coarse_tolerance = v;
      if (k == "squares") opt.thorough.max_squares = static_cast<int>(v);
      if (k == "good") opt.good_fraction = v;
      if (k == "settled") opt.settled_cost = v;
      if (k == "sym") opt.use_symmetry = v != 0.0;
      if (k == "qrounds") opt.quick.rounds = static_cast<int>(v);
      if (k == "qiter") opt.quick.iterations = static_cast<int>(v);
    }
  }
  const pt::pose::PoseEstimator est(model, opt);
  std::mt19937 rng(seed);
  std::vector<double> t_full, t_track, perr, aerr;
  int eligible = 0, good = 0;
  for (int f = 0; f < frames; ++f) {
    const auto s = pt::pose::testing::make_scene(model, rng);
    if (s.points.cols() < 12) continue;
    ++eligible;
    const auto e = est.estimate(s.points);
    t_full.push_back(e.cpu_time_s);
    const double pe = (e.T_viewer_projector.t - s.T_viewer_projector.t).norm();
    const double ae =
        pt::pose::rotation_angle_between(e.T_viewer_projector.R, s.T_viewer_projector.R);
    if (e.ok && pe < 0.1 && ae < 5 * M_PI / 180) {
      ++good;
      perr.push_back(pe);
      aerr.push_back(ae * 180 / M_PI);
    } else if (std::getenv("PT_BENCH_VERBOSE")) {
      const auto tr = est.refine_from(s.points, s.T_viewer_projector, 0.4);
      std::printf(
          "miss: n=%ld ok=%d reason='%s' inl=%d cost=%.4f (truth inl=%d cost=%.4f) pe=%.3f "
          "ae=%.1f amb=%.2f sq=%d hyp=%d\n",
          static_cast<long>(s.points.cols()), e.ok, e.reason.c_str(), e.inliers, e.cost, tr.inliers,
          tr.cost, pe, ae * 180 / M_PI, e.ambiguity, e.squares_tried, e.hypotheses);
    }
    const auto r = est.refine_from(s.points, s.T_viewer_projector, 0.4);
    t_track.push_back(r.cpu_time_s);
  }
  std::printf("frames %d (>=12 dots), yield %.1f %%, median pos %.2f cm, median ang %.2f deg\n",
              eligible, 100.0 * good / std::max(1, eligible), 100 * median(perr), median(aerr));
  std::printf("median CPU time: full search %.3f ms, from prior %.3f ms\n", 1e3 * median(t_full),
              1e3 * median(t_track));
  return 0;
}
