# SPDX-License-Identifier: CC0-1.0
# Virtual cameras of this machine's libcamera build (scripts/libcamera.sh x86_64
# installs this as the virtual pipeline's virtual.yaml) for the libcamera source's
# tests. Both stream 640 x 360 NV12 at 30 fps.
%YAML 1.1
---
# Frames from JPEG files in ./patterntrack-virtual-frames, relative to the working
# directory of the process that opens the camera (each image repeats 4 frames).
"PatternTrackFrames":
  supported_formats:
  - width: 640
    height: 360
    frame_rates:
    - 30
  frames:
    path: "patterntrack-virtual-frames"
  location: "CameraLocationFront"
  model: "PatternTrack frames"
# libcamera's colour-bar test pattern.
"PatternTrackBars":
  supported_formats:
  - width: 640
    height: 360
    frame_rates:
    - 30
  test_pattern: "bars"
  location: "CameraLocationBack"
  model: "PatternTrack bars"
