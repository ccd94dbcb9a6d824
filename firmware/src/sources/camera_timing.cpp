#include "sources/camera_timing.h"

#include <cstdio>
#include <sstream>

namespace pt::fw {
namespace {
std::string us_text(int64_t ns) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.0f us", static_cast<double>(ns) / 1e3);
  return buf;
}
}  // namespace

std::string SensorMode::text() const {
  if (empty()) return "auto";
  return std::to_string(width) + "x" + std::to_string(height) + ":" + std::to_string(bit_depth);
}

SensorMode default_sensor_mode(const std::string& sensor) {
  if (sensor == "ov5647") return {640, 480, 10};
  if (sensor == "imx296") return {1456, 1088, 10};
  return {};
}

bool parse_sensor_mode(const std::string& text, const std::string& sensor, SensorMode* mode,
                       std::string* error) {
  if (text.empty()) {
    *mode = default_sensor_mode(sensor);
    return true;
  }
  if (text == "auto") {
    *mode = {};
    return true;
  }
  unsigned w = 0, h = 0, bits = 0;
  char tail = 0;
  if (std::sscanf(text.c_str(), "%ux%u:%u%c", &w, &h, &bits, &tail) != 3 || w < 16 || h < 16 ||
      w > 16384 || h > 16384 || (bits != 8 && bits != 10 && bits != 12 && bits != 16)) {
    *error = "must be \"WxH:BITS\" (e.g. \"640x480:10\"), \"auto\" or \"\"";
    return false;
  }
  *mode = {w, h, bits};
  return true;
}

int64_t exposure_window_ns(uint32_t exposure_us, const SlotClockConfig& slot) {
  const int64_t readout = slot.rows > 1 ? (slot.rows - 1) * slot.row_time_ns : 0;
  return int64_t{exposure_us} * 1000 + readout;
}

std::string exposure_window_problem(const CameraSourceConfig& camera, const SlotClockConfig& slot) {
  std::ostringstream why;
  if (camera.exposure_us >= camera.frame_duration_us) {
    why << "camera.exposure_us " << camera.exposure_us << " does not fit in a frame of "
        << "camera.frame_duration_us " << camera.frame_duration_us;
    return why.str();
  }
  if (slot.mode == SlotMode::kOff || !slot.schedule.valid()) return "";
  if (slot.mode == SlotMode::kPhaseLock && camera.sensor == "ov5647" &&
      (slot.rows <= 0 || slot.row_time_ns <= 0)) {
    return "slot_clock.rows and row_time_us must describe the OV5647's rolling-shutter readout "
           "in phase_lock mode (rows read out and the mode's line time)";
  }
  const int64_t window = exposure_window_ns(camera.exposure_us, slot);
  if (window > slot.schedule.slot_duration_ns) {
    why << "the exposure window (camera.exposure_us " << camera.exposure_us;
    if (slot.rows > 1 && slot.row_time_ns > 0) {
      why << " + rolling-shutter readout of slot_clock.rows " << slot.rows << " x row_time_us "
          << static_cast<double>(slot.row_time_ns) / 1e3;
    }
    why << " = " << us_text(window) << ") does not fit the capture slot (slot_clock."
        << "slot_duration_us " << us_text(slot.schedule.slot_duration_ns)
        << "): shorten the exposure, read fewer rows or use fewer, longer slots";
    return why.str();
  }
  if (slot.mode == SlotMode::kPhaseLock && slot.schedule.superframe_ns() < slot.min_frame_ns) {
    why << "the superframe (" << slot.schedule.slot_count << " slots of "
        << us_text(slot.schedule.slot_duration_ns) << ") is shorter than the sensor's shortest "
        << "frame (slot_clock.min_frame_us " << us_text(slot.min_frame_ns)
        << "): one frame per superframe is impossible";
    return why.str();
  }
  return "";
}

std::string frame_timing_problem(int64_t mode_min_frame_us, int64_t mode_max_frame_us,
                                 const CameraSourceConfig& camera, const SlotClockConfig& slot) {
  std::ostringstream why;
  const std::string fix = ": pin a faster sensor mode (camera.sensor_mode) or raise the value";
  if (slot.mode == SlotMode::kPhaseLock && slot.min_frame_ns < mode_min_frame_us * 1000) {
    why << "slot_clock.min_frame_us " << us_text(slot.min_frame_ns)
        << " is below the sensor mode's shortest frame (" << mode_min_frame_us << " us)" << fix;
    return why.str();
  }
  if (camera.frame_duration_us < mode_min_frame_us) {
    why << "camera.frame_duration_us " << camera.frame_duration_us
        << " is below the sensor mode's shortest frame (" << mode_min_frame_us << " us)" << fix;
    return why.str();
  }
  if (mode_max_frame_us > 0 && camera.frame_duration_us > mode_max_frame_us) {
    why << "camera.frame_duration_us " << camera.frame_duration_us
        << " is above the sensor mode's longest frame (" << mode_max_frame_us << " us)";
    return why.str();
  }
  if (slot.mode == SlotMode::kPhaseLock && slot.schedule.valid() &&
      slot.schedule.superframe_ns() < mode_min_frame_us * 1000) {
    why << "the superframe (" << us_text(slot.schedule.superframe_ns())
        << ") is shorter than the sensor mode's shortest frame (" << mode_min_frame_us << " us)";
    return why.str();
  }
  return "";
}

}  // namespace pt::fw
