// Passive emitter lock on the camera and emitter timing models (simulator).
//
//   pt_emitter_lock_bench [--seeds N] [--seconds S] [--section K]
//
// 1. Acquisition, one phone in view: frames until locked (the pulse inside
//    the target exposure window and the lock's timing within 0.5 ms, for 10
//    frames in a row), over N seeds (random start phase, clock offsets,
//    control delay 5, 6 or 7 frames), per camera and emission hypothesis.
// 2. Two phones, S seconds: the module's own phone and its peer. Lock time,
//    then the share of 30 FPS frames that catch a clean pulse of the peer,
//    overall and in the seconds the two emitters overlap.
// 3. Three, four and eight phones interleaved: each peer's clean catches per
//    second, with every emitter seen and with the host's capture plan leaving
//    out the module's own phone.
// 4. Eight phones with ARKit duty cycling (emitters paused and resumed with
//    seconds of latency): each peer's clean catches per second and longest
//    gap. --section K runs only section K.
// Every figure comes from the simulator.
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "lock_simulation.h"

namespace {

using pt::sim::CameraKind;
using pt::sim::EmissionOrder;

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(q * static_cast<double>(v.size() - 1) + 0.5)];
}

// First frame of a run of `run` locked frames (frames counted from 1), or -1.
int lock_frame(const std::vector<bool>& locked, int run) {
  int streak = 0;
  for (int i = 0; i < static_cast<int>(locked.size()); ++i) {
    streak = locked[i] ? streak + 1 : 0;
    if (streak == run) return i - run + 2;
  }
  return -1;
}

void acquisition(int seeds) {
  std::printf("\n1. Acquisition, one phone (simulator): frames until locked, %d seeds\n", seeds);
  std::printf("%-30s %-20s %9s %7s %5s %5s %9s\n", "camera", "emitter", "<=30 fr", "median", "p95",
              "max", "delay ok");
  for (CameraKind cam : {CameraKind::kOv5647, CameraKind::kOv5647Vga, CameraKind::kImx296}) {
    for (EmissionOrder order : {EmissionOrder::kOnePhasePerCycle, EmissionOrder::kFourPhaseTrain}) {
      std::vector<double> frames;
      int within = 0, delay_ok = 0, never = 0;
      for (int seed = 1; seed <= seeds; ++seed) {
        auto s = pt::sim::standard_scenario(cam, order, 1, static_cast<uint32_t>(seed));
        if (cam != CameraKind::kImx296) s.camera.control_delay_frames = 5 + seed % 3;
        pt::sim::LockSimulation sim(s);
        std::vector<bool> locked;
        for (int n = 0; n < 120; ++n) locked.push_back(sim.step().locked);
        const int at = lock_frame(locked, 10);
        if (at < 0) ++never;
        frames.push_back(at < 0 ? 1e9 : at);
        within += at > 0 && at <= 30;
        if (cam == CameraKind::kImx296 ||
            sim.lock().control_delay_frames() == s.camera.control_delay_frames)
          ++delay_ok;
      }
      std::printf("%-30s %-20s %8.1f%% %7.0f %5.0f %5s %8.1f%%\n", pt::sim::camera_name(cam),
                  pt::sim::order_name(order), 100.0 * within / seeds, percentile(frames, 0.5),
                  percentile(frames, 0.95),
                  never ? ("-(" + std::to_string(never) + ")").c_str()
                        : std::to_string(static_cast<int>(percentile(frames, 1.0))).c_str(),
                  100.0 * delay_ok / seeds);
    }
  }
}

struct PeerRun {
  int lock_at = -1;        // frame
  int frames_after = 0;    // frames after the lock
  int clean = 0;           // frames that caught a clean pulse of the chosen peer
  int overlap_frames = 0;  // frames in which the two emitters' pulses were within 1.5 ms
  int overlap_clean = 0;
};

// Module on phone 0 watching phone 1 (its own phone's dots are in view too).
PeerRun two_phones(CameraKind cam, EmissionOrder order, uint32_t seed, int frames,
                   bool force_overlap) {
  auto s = pt::sim::standard_scenario(cam, order, 2, seed);
  if (force_overlap) {
    // The peer 50 ppm fast, starting behind the own phone by half what it
    // gains over the run: their pulses meet mid-run.
    s.emitters[0].clock_offset_ppm = 0;
    s.emitters[0].drift_ppm_per_min = 0;
    s.emitters[1].clock_offset_ppm = 50;
    s.emitters[1].drift_ppm_per_min = 0;
    const double gain_ns = 50e-6 * 1e9 * frames / 30.0;
    s.emitters[1].first_cycle_ns = s.emitters[0].first_cycle_ns + static_cast<int64_t>(gain_ns / 2);
  }
  pt::sim::LockSimulation sim(s);
  PeerRun r;
  std::vector<bool> locked;
  bool chosen = false;
  pt::sim::EmitterTimingModel own(0, s.emitters[0]), peer(1, s.emitters[1]);
  for (int n = 0; n < frames; ++n) {
    const pt::sim::FrameRecord f = sim.step();
    if (!chosen) {
      // Peer identity is another stage's job: here the truth names the peer.
      for (const auto& e : sim.lock().emitters()) {
        if (sim.true_emitter_of(e.id) == 1) {
          sim.lock().set_peers({e.id});
          chosen = true;
        }
      }
    }
    const bool on_peer = chosen && f.true_emitter == 1;
    locked.push_back(on_peer && f.locked);
    if (r.lock_at < 0) {
      const int at = lock_frame(locked, 10);
      if (at > 0) r.lock_at = at;
      continue;
    }
    ++r.frames_after;
    const bool clean = on_peer && f.clean;
    r.clean += clean;
    // Overlap: some pulse of the own phone within 1.5 ms of the peer's pulse.
    const auto p =
        peer.emissions_overlapping(f.sensor_timestamp_ns - 40'000'000, f.sensor_timestamp_ns);
    bool overlap = false;
    for (const auto& e : p) {
      for (const auto& o :
           own.emissions_overlapping(e.start_ns - 1'500'000, e.start_ns + 1'500'000))
        overlap |= std::llabs(o.start_ns - e.start_ns) < 1'500'000;
    }
    r.overlap_frames += overlap;
    r.overlap_clean += overlap && clean;
  }
  return r;
}

void two_phone_study(int seeds, int seconds) {
  const int frames = seconds * 30;
  std::printf(
      "\n2. Two phones, %d s at 30 FPS (simulator), %d seeds: lock time, clean catches of the "
      "peer\n",
      seconds, seeds);
  std::printf("%-30s %-20s %-8s %10s %12s %12s %14s\n", "camera", "emitter", "start", "lock<=1s",
              "lock med fr", "clean med", "clean overlap");
  for (CameraKind cam : {CameraKind::kOv5647, CameraKind::kImx296}) {
    for (EmissionOrder order : {EmissionOrder::kOnePhasePerCycle, EmissionOrder::kFourPhaseTrain}) {
      for (bool force : {false, true}) {
        std::vector<double> lock_at, clean;
        int fast = 0, ov = 0, ov_clean = 0;
        for (int seed = 1; seed <= seeds; ++seed) {
          const PeerRun r = two_phones(cam, order, static_cast<uint32_t>(seed), frames, force);
          lock_at.push_back(r.lock_at < 0 ? 1e9 : r.lock_at);
          fast += r.lock_at > 0 && r.lock_at <= 30;
          clean.push_back(r.frames_after ? 100.0 * r.clean / r.frames_after : 0);
          ov += r.overlap_frames;
          ov_clean += r.overlap_clean;
        }
        std::printf("%-30s %-20s %-8s %9.1f%% %12.0f %11.1f%% %13.1f%%\n",
                    pt::sim::camera_name(cam), pt::sim::order_name(order),
                    force ? "overlap" : "random", 100.0 * fast / seeds, percentile(lock_at, 0.5),
                    percentile(clean, 0.5), ov ? 100.0 * ov_clean / ov : 0.0);
      }
    }
  }
}

struct PeerCatches {
  std::vector<double> rates;   // clean catches per second, phones 1 ..
  std::vector<double> gaps_s;  // longest stretch without a clean catch, phones 1 ..
};

// Clean catches of each peer (phones 1 ..) after the first second.
// plan: the host's capture plan leaves out the module's own phone (phone 0):
// once a second its tracks are named (the truth stands in for the host's peer
// identity) and the lock's filter set to every emitter but those, as the host
// re-sends the plan when the own track's id changes.
PeerCatches peer_catches(const pt::sim::LockScenario& s, int seconds, bool plan) {
  const int frames = seconds * 30;
  const int phones = static_cast<int>(s.emitters.size());
  pt::sim::LockSimulation sim(s);
  std::vector<int> clean(phones, 0), last(phones, 30), gap(phones, 0);
  for (int n = 0; n < frames; ++n) {
    if (plan && n % 30 == 29) {
      pt::fw::PeerFilter own;
      for (const auto& e : sim.lock().emitters())
        if (sim.true_emitter_of(e.id) == 0) own.emitter_ids.push_back(e.id);
      sim.lock().set_peer_filter(own);
    }
    const pt::sim::FrameRecord f = sim.step();
    // Counted from the second second on (the first is acquisition).
    if (n >= 30 && f.clean && f.true_emitter >= 0) {
      const int p = f.true_emitter;
      ++clean[p];
      gap[p] = std::max(gap[p], n - last[p]);
      last[p] = n;
    }
  }
  PeerCatches out;
  for (int p = 1; p < phones; ++p) {
    out.rates.push_back(clean[p] / (seconds - 1.0));
    out.gaps_s.push_back(std::max(gap[p], frames - last[p]) / 30.0);
  }
  return out;
}

std::vector<double> peer_rates(CameraKind cam, EmissionOrder order, int phones, uint32_t seed,
                               int seconds, bool plan) {
  return peer_catches(pt::sim::standard_scenario(cam, order, phones, seed), seconds, plan).rates;
}

// ARKit duty cycling, the rule of patterntrack.links.DutyCycle: the phones
// split into groups of at most max_running (phone p in group p % groups);
// group g runs its session in slots g, g + groups, ... of slot_s. The host
// asks 1.5 s ahead of each slot boundary; each phone's emitter stops or
// starts after its own latency, drawn per request from 0.5 .. 2.5 s, so
// groups overlap or leave gaps of up to a second.
void add_duty_cycle(pt::sim::LockScenario* s, int max_running, double slot_s, int seconds,
                    uint32_t seed) {
  const int phones = static_cast<int>(s->emitters.size());
  const int groups = (phones + max_running - 1) / max_running;
  std::mt19937 rng(seed * 31u + 5u);
  std::uniform_real_distribution<double> latency_s(0.5, 2.5);
  constexpr double kAskAhead_s = 1.5;
  const int slots = static_cast<int>(seconds / slot_s) + 2;
  auto at_ns = [&](double t_s) { return s->start_ns + static_cast<int64_t>(t_s * 1e9); };
  for (int p = 0; p < phones; ++p) {
    const int g = p % groups;
    double off_from = g == 0 ? -1 : 0;  // the run starts in slot 0: group 0 on, the rest off
    for (int k = 1; k < slots; ++k) {
      const bool runs = k % groups == g, ran = (k - 1) % groups == g;
      if (runs == ran) continue;
      const double t = k * slot_s - kAskAhead_s + latency_s(rng);
      if (runs) {
        s->emitters[p].absent.emplace_back(at_ns(off_from), at_ns(t));
        off_from = -1;
      } else {
        off_from = t;
      }
    }
    if (off_from >= 0) s->emitters[p].absent.emplace_back(at_ns(off_from), at_ns(slots * slot_s));
  }
}

void duty_cycle_study(int seeds, int seconds) {
  constexpr int kPhones = 8, kRunning = 3;
  constexpr double kSlot_s = 6.0;
  std::printf(
      "\n4. Eight phones, ARKit duty cycling (simulator), %d s, %d seeds: %d phones emit at "
      "a time,\n   %.0f s slots, 0.5-2.5 s pause/resume latency; capture plan leaving out "
      "the own phone\n",
      seconds, seeds, kRunning, kSlot_s);
  std::printf("%-30s %-20s %10s %10s %11s %12s %12s\n", "camera", "emitter", "med/s", "worst /s",
              ">=1/s", "gap med s", "gap worst s");
  for (CameraKind cam : {CameraKind::kOv5647, CameraKind::kImx296}) {
    for (EmissionOrder order : {EmissionOrder::kOnePhasePerCycle, EmissionOrder::kFourPhaseTrain}) {
      std::vector<double> rates, gaps;
      for (int seed = 1; seed <= seeds; ++seed) {
        auto s = pt::sim::standard_scenario(cam, order, kPhones, static_cast<uint32_t>(seed));
        add_duty_cycle(&s, kRunning, kSlot_s, seconds, static_cast<uint32_t>(seed));
        const PeerCatches c = peer_catches(s, seconds, true);
        rates.insert(rates.end(), c.rates.begin(), c.rates.end());
        gaps.insert(gaps.end(), c.gaps_s.begin(), c.gaps_s.end());
      }
      const auto at_1 =
          std::count_if(rates.begin(), rates.end(), [](double r) { return r >= 1.0; });
      std::printf("%-30s %-20s %10.1f %10.1f %10.0f%% %12.1f %12.1f\n", pt::sim::camera_name(cam),
                  pt::sim::order_name(order), percentile(rates, 0.5), percentile(rates, 0.0),
                  100.0 * static_cast<double>(at_1) / static_cast<double>(rates.size()),
                  percentile(gaps, 0.5), percentile(gaps, 1.0));
    }
  }
}

void crowd_study(int seeds, int seconds) {
  std::printf(
      "\n3. Peers interleaved, %d s (simulator), %d seeds: clean catches per second per peer,\n"
      "   every emitter seen / with the capture plan leaving out the module's own phone\n",
      seconds, seeds);
  std::printf("%-30s %-20s %7s %10s %10s %10s %10s %12s %11s\n", "camera", "emitter", "phones",
              "all med/s", "all worst", "plan med/s", "plan worst", "plan >=10/s", "plan >=1/s");
  for (CameraKind cam : {CameraKind::kOv5647, CameraKind::kImx296}) {
    for (EmissionOrder order : {EmissionOrder::kOnePhasePerCycle, EmissionOrder::kFourPhaseTrain}) {
      for (int phones : {3, 4, 8}) {
        std::vector<double> all, planned;
        for (int seed = 1; seed <= seeds; ++seed) {
          for (double r :
               peer_rates(cam, order, phones, static_cast<uint32_t>(seed), seconds, false))
            all.push_back(r);
          for (double r :
               peer_rates(cam, order, phones, static_cast<uint32_t>(seed), seconds, true))
            planned.push_back(r);
        }
        auto share_at = [&](double rate) {
          const auto n =
              std::count_if(planned.begin(), planned.end(), [rate](double r) { return r >= rate; });
          return 100.0 * static_cast<double>(n) / static_cast<double>(planned.size());
        };
        std::printf("%-30s %-20s %7d %10.1f %10.1f %10.1f %10.1f %11.0f%% %10.0f%%\n",
                    pt::sim::camera_name(cam), pt::sim::order_name(order), phones,
                    percentile(all, 0.5), percentile(all, 0.0), percentile(planned, 0.5),
                    percentile(planned, 0.0), share_at(10.0), share_at(1.0));
      }
    }
  }
}

}  // namespace

int main(int argc, char** argv) {
  int seeds = 200, seconds = 30, section = 0;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--seeds"))
      seeds = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--seconds"))
      seconds = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--section"))
      section = std::atoi(argv[i + 1]);
    else {
      std::fprintf(stderr,
                   "usage: pt_emitter_lock_bench [--seeds N] [--seconds S] [--section K]\n");
      return 2;
    }
  }
  if (seeds < 1 || seconds < 2 || section < 0 || section > 4) {
    std::fprintf(stderr, "pt_emitter_lock_bench: --seeds >= 1, --seconds >= 2, --section 1 .. 4\n");
    return 2;
  }
  std::printf("Passive emitter lock, simulator figures (camera and emitter timing models)\n");
  if (section == 0 || section == 1) acquisition(seeds);
  if (section == 0 || section == 2) two_phone_study(std::max(1, seeds / 10), seconds);
  if (section == 0 || section == 3) crowd_study(std::max(1, seeds / 20), seconds);
  if (section == 0 || section == 4) duty_cycle_study(std::max(1, seeds / 20), seconds);
  return 0;
}
