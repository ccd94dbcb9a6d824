// FileSource: a capture folder as a frame source (file:DIR and sim[:DIR]).
//
// file: frames in order; with loop = false (and always with --once) next()
// returns kEnd after the last frame. fps > 0 paces frames in real time.
// sim: the same with real-time pacing at fps and looping, timestamped on the
// module clock when each frame is due (unpaced: at hand-out), as a camera
// stamps its frames. Like a sensor, a paced sim source streams on whether or
// not its frames are taken: once the daemon is more than drop_after_frames
// periods behind, the frames it missed are lost (a gap in the sequence,
// counted in dropped()) and it goes on with the frame due now. A camera's frames
// arrive by DMA at no CPU cost, so the sim source decodes its folder ahead, in
// start(), up to preload_bytes of decoded frames (default_sim_preload_bytes());
// frames past that budget are decoded at hand-out, as the file source does.
// A frame that cannot be read returns kBadFrame with the reason; the next
// call moves on to the following frame.
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

#include "sources/capture_folder.h"
#include "sources/frame_source.h"

namespace pt::fw {

// Decode-ahead budget of a sim source, bytes: 1 GiB, at most 1/16 of physical memory.
std::size_t default_sim_preload_bytes();

class FileSource : public FrameSource {
 public:
  FileSource(std::string dir, double fps, bool loop, bool live_timestamps);
  // Bytes of decoded frames start() keeps (default: the sim budget for a sim
  // source, 0 for a file source); takes effect at the next start().
  void set_preload_bytes(std::size_t bytes) { preload_bytes_ = bytes; }
  std::size_t preloaded_frames() const { return ahead_.size(); }
  // Frames in one pass of the folder (0 before start()).
  std::size_t frames() const { return folder_ ? folder_->size() : 0; }
  // Paced sim source: how many frame periods the daemon may fall behind (the
  // camera's buffer queue) before frames are lost; 0 never loses any.
  void set_drop_after_frames(int frames) { drop_after_frames_ = std::max(frames, 0); }
  uint64_t dropped() const { return dropped_; }
  std::string name() const override;
  void start() override;
  void stop() override {}
  NextStatus next(SourceFrame* frame, int timeout_ms, std::string* error) override;
  void release(int64_t frame_duration_ns) override;
  void start_stream_at(int64_t module_ns) override;
  const CameraModel& camera() const override;

 private:
  std::string dir_;
  double fps_;
  bool loop_;
  bool live_;
  struct Decoded {
    CapturedFrame frame;
    std::string error;  // non-empty: the frame could not be read
  };
  std::size_t preload_bytes_;
  std::unique_ptr<CaptureFolder> folder_;
  std::vector<Decoded> ahead_;  // frames 0 .. ahead_.size() - 1, decoded at start()
  uint64_t position_ = 0;       // frames of the stream passed (handed out or lost), all laps
  uint64_t dropped_ = 0;
  int drop_after_frames_ = 0;
  CapturedFrame current_;
  int64_t next_due_ns_ = 0;
  int64_t frame_duration_ns_ = 0;
};

}  // namespace pt::fw
