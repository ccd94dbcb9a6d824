// LibcameraSource: the module's camera through libcamera.
//
// Configures one stream of the configured size with a luma-first 8-bit
// format (R8 for mono sensors, else the Y plane of YUV420 or NV12 from the
// ISP), with the sensor mode pinned (camera.sensor_mode: the OV5647's 2x2
// binned 640x480 mode, 16.0 ms shortest frame, instead of the 1080p mode
// libcamera picks for 640x360, 32.7 ms) and, on the OV5647, the NoIR tuning
// (camera.tuning_file; no IR-cut filter: the default tuning's colour
// processing is wrong for 940 nm). Manual exposure and gain, a fixed frame
// duration (FrameDurationLimits min = max). Buffers are dma-bufs mapped once
// at start; libcamera's completion thread hands finished requests to the
// processing thread through a queue; next() waits up to the timeout.
//
// Frame time: SensorTimestamp is the start of the frame's readout (first
// row), so the first row's exposure starts ExposureTime (the frame's
// metadata) earlier. Frames whose buffer reports an error are skipped and
// counted. release(d) requeues the request with frame duration d for that one
// request (a one-shot phase correction) or the nominal duration; the delay
// until a duration shows in a frame's FrameDuration metadata is measured
// (SourceFrame::control_delay_frames).
//
// Errors that stop a start (no camera, camera busy, format or mode refused,
// no intrinsics file, an exposure window that cannot fit the capture slot,
// frame durations the mode cannot do) throw SourceError with what to check.
#pragma once

#include <memory>
#include <string>

#include "config.h"
#include "sources/frame_source.h"

namespace pt::fw {

// id: libcamera camera id, or an index ("0"), or "" for the first camera.
// slot: the slot clock the frames must fit (checked at start).
std::unique_ptr<FrameSource> make_libcamera_source(const std::string& id,
                                                   const CameraSourceConfig& config,
                                                   const SlotClockConfig& slot);

}  // namespace pt::fw
