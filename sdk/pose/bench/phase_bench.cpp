// Phase benchmark (simulator): yield and median CPU time of the single-frame search
// with the whole-lattice model on synthetic frames of each single emission phase,
// each two-phase mix and the whole lattice; and the one-phase model on its own phase
// as the reference. A frame is good within 10 cm and 5 deg (also printed: within 10 cm
// and 0.6 deg, the whole lattice's target). Exact model rays, noise
// and outliers as synthetic_scene.h. Usage: pt_phase_bench [frames] [seed] [rows], rows
// one of the row names (e.g. 0+1+2+3) to run that row alone (for a profiler); the
// pattern directory is $PT_PATTERNS_DIR or the build's.
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <set>
#include <string>

#include "patterntrack/pose/pose_estimator.h"
#include "synthetic_scene.h"

using pt::PatternModel;
using pt::pose::PoseEstimator;

namespace {

// The row's name: its phases joined by '+'.
std::string row_name(const std::set<int>& phases) {
  std::string name;
  for (const int p : phases) name += (name.empty() ? "" : "+") + std::to_string(p);
  return name;
}

// Frames of the dots of `phases` (and the outliers) until `frames` have 20 or more dots.
void run(const PatternModel& lattice, const PoseEstimator& est, const std::set<int>& phases,
         int frames, unsigned seed, const char* label) {
  std::mt19937 rng(seed);
  std::vector<double> cpu;
  int good = 0, fine = 0;
  while (static_cast<int>(cpu.size()) < frames) {
    const auto s = pt::pose::testing::make_scene(lattice, rng);
    std::vector<int> keep;
    for (Eigen::Index i = 0; i < s.points.cols(); ++i)
      if (s.ids[i] < 0 || phases.count(lattice.dots()[s.ids[i]].phase)) keep.push_back(i);
    if (keep.size() < 20) continue;
    Eigen::Matrix3Xd P(3, static_cast<Eigen::Index>(keep.size()));
    for (std::size_t k = 0; k < keep.size(); ++k)
      P.col(static_cast<Eigen::Index>(k)) = s.points.col(keep[k]);
    const auto e = est.estimate(P);
    cpu.push_back(e.cpu_time_s);
    const bool near = e.ok && (e.T_viewer_projector.t - s.T_viewer_projector.t).norm() < 0.1;
    const double angle =
        pt::pose::rotation_angle_between(e.T_viewer_projector.R, s.T_viewer_projector.R);
    good += near && angle < 5 * M_PI / 180;
    fine += near && angle < 0.6 * M_PI / 180;
  }
  std::sort(cpu.begin(), cpu.end());
  std::printf("%-12s phases %-8s yield %5.1f %% (0.6 deg: %5.1f %%)  median CPU %7.2f ms\n", label,
              row_name(phases).c_str(), 100.0 * good / frames, 100.0 * fine / frames,
              1e3 * cpu[cpu.size() / 2]);
}

}  // namespace

int main(int argc, char** argv) {
  const int frames = argc > 1 ? std::atoi(argv[1]) : 60;
  const unsigned seed = argc > 2 ? static_cast<unsigned>(std::atoi(argv[2])) : 5u;
  const std::string only = argc > 3 ? argv[3] : "";
  const char* pat = std::getenv("PT_PATTERNS_DIR");
  const std::string path = std::string(pat ? pat : PT_PATTERNS_DIR_DEFAULT) + "/iphone-lidar.json";
  const PatternModel lattice = PatternModel::from_file(path, "all");
  const PatternModel phase = lattice.select(lattice.default_phase());
  const PoseEstimator all(lattice), one(phase);
  std::printf("pt_phase_bench (simulator, exact model): %d frames per row, seed %u\n", frames,
              seed);
  if (only.empty()) run(lattice, one, {phase.phase_indices()[0]}, frames, seed, "one-phase");
  for (const std::set<int>& mix : std::vector<std::set<int>>{
           {0}, {1}, {2}, {3}, {0, 1}, {1, 2}, {2, 3}, {0, 2}, {1, 3}, {0, 3}, {0, 1, 2, 3}})
    if (only.empty() || only == row_name(mix))
      run(lattice, all, mix, frames, seed, "whole-lattice");
  return 0;
}
