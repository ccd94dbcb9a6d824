// CaptureFolder: reads the capture-folder format of docs/capture-folder.md
// (the one rule sdk/python/patterntrack/capture.py follows too).
//
//   camera.json              intrinsics (pt::CameraModel)
//   frames/NNNNNN.png        8- or 16-bit mono IR frame (the only required file per frame)
//   frames/NNNNNN.depth.png  optional 16-bit z depth in mm registered to the IR frame, 0 = none
//   frames/NNNNNN.plane.json optional {"n": [nx, ny, nz], "d": d}, IR camera frame, metres, |n| = 1
//   frames/NNNNNN.json       optional metadata; read here: "timestamp_s" (first row's
//                            exposure start, module clock), "exposure_s", "row_time_s", "index"
//
// open() fails (CaptureFolderError) when the folder cannot be used at all:
// no camera.json, bad intrinsics, no frames, an entry of frames/ that is not a
// frame file. read(i) fails for one bad frame (missing or truncated PNG, size
// differs from camera.json, malformed side files) with a message naming the
// file, so a caller can log it and go on to the next frame.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "image.h"
#include "patterntrack/camera_model.h"
#include "surface.h"

namespace pt::fw {

class CaptureFolderError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct CapturedFrame {
  std::string name;  // "000123"
  Image image;
  Surface surface;
  std::optional<int64_t> timestamp_ns;
  std::optional<uint32_t> exposure_us;
  std::optional<uint32_t> row_time_ns;
};

class CaptureFolder {
 public:
  static CaptureFolder open(const std::string& dir);

  const std::string& dir() const { return dir_; }
  const CameraModel& camera() const { return camera_; }
  std::size_t size() const { return names_.size(); }
  const std::string& frame_name(std::size_t i) const { return names_.at(i); }
  CapturedFrame read(std::size_t i) const;

 private:
  std::string dir_;
  CameraModel camera_;
  std::vector<std::string> names_;  // frame names in index order
  std::vector<uint8_t> has_png_;    // per frame: its NNNNNN.png exists
};

}  // namespace pt::fw
