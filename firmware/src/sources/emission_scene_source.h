// EmissionSceneSource: a simulated camera watching free-running phone emitters
// (patterntrackd --source emissions:DIR).
//
// The folder holds, per scene time step (step_s apart), what the module's
// camera would see lit by one emission alone, and the scene without any:
//
//   manifest.json                 camera timing, step_s, steps, the emitters'
//                                 timing (firmware/sim EmitterTimingParams), an
//                                 optional truth_log path, loop (start the scene
//                                 over after its last step; else the stream ends)
//   background/                   capture folder, one frame per step: ambient and
//                                 noise at the camera's exposure, with the viewer
//                                 phone's depth map and plane (for lifting)
//   emitter-<id>-phase-<p>/       capture folder, one frame per step: the dots of
//                                 one full pulse of that emitter's phase p, signal
//                                 above black only (16-bit, 256 per 8-bit DN)
//
// Each frame advances a camera timing model (firmware/sim): a rolling shutter
// (OV5647) runs free, taking the frame durations the lock requests after its
// control delay; a global shutter (IMX296) exposes where the lock triggers it
// (this source is the daemon's trigger sink). The frame is the background of
// the step nearest the exposure's middle plus, row by row, every emission whose
// pulse overlaps that row's exposure window, weighted by the share of the pulse
// it holds. Frames are handed out in real time on the module clock, when their
// readout ends; a trigger whose time has passed is skipped, as the GPIO trigger
// does. A restart (stop, start) restarts the camera's stream, not the scene or
// the phones' clocks. With a truth_log every frame appends one JSON line: its exposure start
// (the dot frame's timestamp), step and the emissions it holds.
//
// Like a camera's DMA, nothing is decoded while streaming: start() decodes the
// emission images (kept sparse: their lit pixels) and the backgrounds, those past
// the sim source's budget (default_sim_preload_bytes) at hand-out.
//
// What it simulates: exposure timing, control delay, sensor clock, jitter,
// emitter clocks and phase rotation. What it does not: the lit dots' shot noise
// (the background carries the noise), motion within one step, saturation other
// than clipping at full scale.
#pragma once

#include <cstdint>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include "camera_timing_model.h"
#include "emitter_timing_model.h"
#include "sources/capture_folder.h"
#include "sources/frame_source.h"
#include "trigger_sink.h"

namespace pt::fw {

struct EmissionSceneManifest {
  std::string camera = "imx296-trigger";  // "imx296-trigger" | "ov5647-1080p" | "ov5647-vga"
  sim::CameraTimingParams camera_timing;
  uint32_t camera_seed = 1;
  int64_t frame_duration_ns = 33'333'333;  // rolling: the free-running start
  int64_t exposure_ns = 1'000'000;
  int64_t step_ns = 0;
  int steps = 0;
  int64_t start_lead_ns = 100'000'000;  // module clock: scene time 0 is this after start()
  std::vector<std::pair<int, sim::EmitterTimingParams>> emitters;  // id, first_cycle from t = 0
  std::string truth_log;                                           // empty: none
  bool loop = false;
};

// Reads DIR/manifest.json; throws SourceError naming the field at fault.
EmissionSceneManifest read_emission_scene_manifest(const std::string& dir);

class EmissionSceneSource : public FrameSource, public TriggerSink {
 public:
  explicit EmissionSceneSource(std::string dir);

  std::string name() const override { return "emissions:" + dir_; }
  void start() override;
  void stop() override;
  NextStatus next(SourceFrame* frame, int timeout_ms, std::string* error) override;
  void release(int64_t frame_duration_ns) override;
  const CameraModel& camera() const override;
  void set_exposure(uint32_t exposure_us, double analogue_gain) override;
  bool is_camera() const override { return true; }  // steerable: the lock aims it
  void fire_at(int64_t start_ns, int64_t exposure_ns) override;

  const EmissionSceneManifest& manifest() const { return manifest_; }
  // Module-clock time of scene time 0 (valid after start()).
  int64_t origin_ns() const { return origin_ns_; }
  uint64_t skipped_triggers() const { return skipped_triggers_; }

 private:
  struct Lit {
    sim::Emission emission;
    double weight;       // largest share of the pulse any row held
    int first_row = -1;  // rows holding some of it
    int last_row = -1;
  };
  // The lit pixels of one emission image: index y * width + x, 8-bit DN at a full pulse.
  struct SparseImage {
    std::vector<uint32_t> pixel;
    std::vector<float> dn;
  };
  void preload();
  const CapturedFrame& background(int step);
  void compose(const sim::SimFrame& f, int step, std::vector<Lit>* lit);
  void log_truth(int64_t timestamp_ns, int step, const std::vector<Lit>& lit);

  std::string dir_;
  EmissionSceneManifest manifest_;
  std::unique_ptr<CaptureFolder> background_;
  std::map<std::pair<int, int>, std::vector<SparseImage>> emission_images_;  // per step
  std::vector<sim::EmitterTimingModel> emitters_;
  std::unique_ptr<sim::CameraTimingModel> model_;
  int64_t origin_ns_ = 0;
  uint32_t starts_ = 0;  // camera (re)starts: each a fresh sensor stream
  int64_t exposure_ns_ = 0;
  uint32_t current_sequence_ = 0;
  std::vector<CapturedFrame> backgrounds_;  // steps 0 .. size() - 1, decoded at start
  CapturedFrame late_background_;           // a step past those, decoded at hand-out
  int late_step_ = -1;
  Image image_;
  std::mutex triggers_mutex_;
  std::vector<std::pair<int64_t, int64_t>> triggers_;  // (start, exposure), time order
  uint64_t skipped_triggers_ = 0;
  std::ofstream truth_;
};

}  // namespace pt::fw
