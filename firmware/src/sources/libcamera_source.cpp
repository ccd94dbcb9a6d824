#include "sources/libcamera_source.h"

#include <libcamera/camera.h>
#include <libcamera/camera_manager.h>
#include <libcamera/formats.h>
#include <libcamera/framebuffer_allocator.h>
#include <libcamera/request.h>
#include <libcamera/stream.h>
#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <condition_variable>
#include <cstdlib>
#include <deque>
#include <map>
#include <mutex>

#include "log.h"
#include "sources/camera_timing.h"
#include "sources/control_delay.h"
#include "sources/libcamera_compat.h"

namespace pt::fw {
namespace {

using namespace libcamera;

// Where Raspberry Pi OS keeps the VC4 ISP's tuning files.
constexpr const char* kRpiTuningDir = "/usr/share/libcamera/ipa/rpi/vc4/";

// Reported frame durations match a request within this (whole sensor lines).
constexpr int64_t kFrameDurationToleranceNs = 100'000;

class LibcameraSource : public FrameSource {
 public:
  LibcameraSource(std::string id, CameraSourceConfig cfg, SlotClockConfig slot)
      : id_(std::move(id)),
        cfg_(std::move(cfg)),
        slot_(std::move(slot)),
        duration_meter_(std::max<int64_t>(kFrameDurationToleranceNs, 2 * slot_.line_ns)) {}
  ~LibcameraSource() override { stop(); }

  std::string name() const override { return "libcamera:" + (camera_ ? camera_->id() : id_); }
  const CameraModel& camera() const override { return model_; }
  bool is_camera() const override { return true; }

  void start() override {
    try {
      model_ = CameraModel::from_file(cfg_.camera_file);
    } catch (const CameraModelError& e) {
      throw SourceError(std::string("camera intrinsics: ") + e.what() +
                        " (run `patterntrack calibrate` and install camera.json)");
    }
    if (model_.width() != cfg_.width || model_.height() != cfg_.height) {
      throw SourceError("camera intrinsics are for " + std::to_string(model_.width()) + "x" +
                        std::to_string(model_.height()) + " but camera.width/height ask for " +
                        std::to_string(cfg_.width) + "x" + std::to_string(cfg_.height));
    }
    const std::string window = exposure_window_problem(cfg_, slot_);
    if (!window.empty()) throw SourceError("camera config: " + window);
    std::string err;
    if (!parse_sensor_mode(cfg_.sensor_mode, cfg_.sensor, &mode_, &err)) {
      throw SourceError("camera.sensor_mode: " + err);
    }
    select_tuning_file();
    manager_ = std::make_unique<CameraManager>();
    if (manager_->start() != 0) {
      manager_.reset();
      throw SourceError("libcamera camera manager failed to start");
    }
    camera_ = pick_camera(&err);
    if (!camera_) {
      stop();
      throw SourceError(err);
    }
    if (camera_->acquire() != 0) {
      camera_.reset();
      stop();
      throw SourceError("camera busy (another program has it open)");
    }
    acquired_ = true;
    // A vector converts to StreamRoles (0.0.x) and to Span<const StreamRole> (current).
    const std::vector<StreamRole> roles = {StreamRole::Viewfinder};
    config_ = camera_->generateConfiguration(roles);
    if (!config_ || config_->empty()) {
      stop();
      throw SourceError("camera offers no viewfinder stream");
    }
    StreamConfiguration& sc = config_->at(0);
    sc.size = Size(static_cast<unsigned>(cfg_.width), static_cast<unsigned>(cfg_.height));
    sc.bufferCount = static_cast<unsigned>(cfg_.buffers);
    if (!mode_.empty() &&
        !lc::set_sensor_mode(*config_, mode_.width, mode_.height, mode_.bit_depth)) {
      PT_WARN("this libcamera cannot pin the sensor mode " << mode_.text()
                                                           << ": the pipeline chooses it");
    }
    // Formats whose first plane is 8-bit luma: mono sensors, then the ISP's YUV.
    bool ok = false;
    for (const PixelFormat& f : {formats::R8, formats::YUV420, formats::NV12}) {
      sc.pixelFormat = f;
      if (config_->validate() != CameraConfiguration::Invalid && sc.pixelFormat == f) {
        ok = true;
        break;
      }
    }
    if (!ok) {
      stop();
      throw SourceError("camera offers none of R8, YUV420, NV12 (8-bit luma first) at " +
                        std::to_string(cfg_.width) + "x" + std::to_string(cfg_.height) +
                        (mode_.empty() ? "" : " in sensor mode " + mode_.text()));
    }
    if (sc.size.width != static_cast<unsigned>(cfg_.width) ||
        sc.size.height != static_cast<unsigned>(cfg_.height)) {
      stop();
      throw SourceError("camera cannot deliver " + std::to_string(cfg_.width) + "x" +
                        std::to_string(cfg_.height) + " (offers " + sc.size.toString() + ")");
    }
    if (camera_->configure(config_.get()) != 0) {
      stop();
      throw SourceError(
          "camera refused the configuration " + sc.toString() +
          (mode_.empty() ? "" : " (sensor mode " + mode_.text() + ": check camera.sensor_mode)"));
    }
    // The configured mode's frame durations (FrameDurationLimits, us).
    const auto limits = camera_->controls().find(&controls::FrameDurationLimits);
    if (limits != camera_->controls().end()) {
      const int64_t lo = limits->second.min().get<int64_t>();
      const int64_t hi = limits->second.max().get<int64_t>();
      const std::string timing = frame_timing_problem(lo, hi, cfg_, slot_);
      if (!timing.empty()) {
        stop();
        throw SourceError("camera config: " + timing);
      }
      PT_INFO("sensor mode " << mode_.text() << ": frames of " << lo << " to " << hi << " us");
    }
    stream_ = sc.stream();
    stride_ = static_cast<int>(sc.stride);
    allocator_ = std::make_unique<FrameBufferAllocator>(camera_);
    if (allocator_->allocate(stream_) < 0) {
      stop();
      throw SourceError("cannot allocate camera buffers");
    }
    for (const std::unique_ptr<FrameBuffer>& buffer : allocator_->buffers(stream_)) {
      // Map the luma plane (plane 0) of each dma-buf once.
      const FrameBuffer::Plane& plane = buffer->planes()[0];
      const std::size_t len = plane.offset + plane.length;
      void* mem = ::mmap(nullptr, len, PROT_READ, MAP_SHARED, plane.fd.get(), 0);
      if (mem == MAP_FAILED) {
        stop();
        throw SourceError("cannot map a camera buffer");
      }
      maps_[buffer.get()] = {static_cast<uint8_t*>(mem), len, plane.offset};
      std::unique_ptr<Request> req = camera_->createRequest();
      if (!req || req->addBuffer(stream_, buffer.get()) != 0) {
        stop();
        throw SourceError("cannot create a camera request");
      }
      set_controls(req.get(), 0);
      requests_.push_back(std::move(req));
    }
    camera_->requestCompleted.connect(this, &LibcameraSource::on_complete);
    ControlList start_controls(controls::controls);
    if (supports(controls::ExposureTime)) {
      lc::set_manual_exposure(start_controls, static_cast<int32_t>(current_exposure_us()),
                              static_cast<float>(gain_ > 0 ? gain_ : cfg_.analogue_gain));
    }
    if (supports(controls::FrameDurationLimits)) {
      lc::set_frame_duration(start_controls, int64_t{cfg_.frame_duration_us} * 1000);
    }
    if (camera_->start(&start_controls) != 0) {
      stop();
      throw SourceError("camera failed to start streaming");
    }
    running_ = true;
    error_frames_ = 0;
    for (auto& r : requests_) camera_->queueRequest(r.get());
    PT_INFO("camera " << camera_->id() << ": " << sc.toString() << ", libcamera "
                      << LIBCAMERA_VERSION_MAJOR << "." << LIBCAMERA_VERSION_MINOR << "."
                      << LIBCAMERA_VERSION_PATCH);
  }

  void stop() override {
    if (camera_ && running_) camera_->stop();
    running_ = false;
    if (camera_) camera_->requestCompleted.disconnect(this, &LibcameraSource::on_complete);
    {
      std::lock_guard<std::mutex> lock(mutex_);
      done_.clear();
    }
    current_ = nullptr;
    requests_.clear();
    for (auto& [buf, m] : maps_) ::munmap(m.base, m.length);
    maps_.clear();
    allocator_.reset();
    config_.reset();
    if (camera_ && acquired_) camera_->release();
    acquired_ = false;
    camera_.reset();
    if (manager_) manager_->stop();
    manager_.reset();
  }

  NextStatus next(SourceFrame* frame, int timeout_ms, std::string* error) override {
    Request* req = nullptr;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      if (!cv_.wait_for(lock, std::chrono::milliseconds(timeout_ms),
                        [&] { return !done_.empty(); })) {
        return NextStatus::kTimeout;
      }
      req = done_.front();
      done_.pop_front();
    }
    current_ = req;
    FrameBuffer* buffer = req->buffers().begin()->second;
    const FrameMetadata& fm = buffer->metadata();
    current_sequence_ = fm.sequence;
    if (req->status() != Request::RequestComplete) {
      *error = "camera request cancelled";
      release(0);
      return NextStatus::kBadFrame;
    }
    if (fm.status != FrameMetadata::FrameSuccess) {
      ++error_frames_;
      *error = "camera frame " + std::to_string(fm.sequence) + " reported an error (" +
               std::to_string(error_frames_) + " so far)";
      release(0);
      return NextStatus::kBadFrame;
    }
    const ControlList& md = req->metadata();
    const auto sensor_ts = md.get(controls::SensorTimestamp);
    if (!sensor_ts) {
      *error = "camera frame " + std::to_string(fm.sequence) + " has no SensorTimestamp";
      release(0);
      return NextStatus::kBadFrame;
    }
    const Mapping& m = maps_.at(buffer);
    frame->image = ImageView{m.base + m.offset, cfg_.width, cfg_.height, stride_, 8, 255};
    // SensorTimestamp: start of the first row's readout; its exposure began
    // ExposureTime earlier (the applied value; the requested one when the
    // camera does not report it).
    const int64_t exposure_us =
        md.get(controls::ExposureTime).value_or(static_cast<int32_t>(current_exposure_us()));
    frame->exposure_us = static_cast<uint32_t>(exposure_us);
    frame->timestamp_ns = *sensor_ts - exposure_us * 1000;
    frame->row_time_ns = 0;
    frame->surface = Surface{};
    frame->sequence = fm.sequence;
    frame->name = std::to_string(frame->sequence);
    frame->frame_duration_ns = 0;
    if (const auto fd = md.get(controls::FrameDuration)) {
      frame->frame_duration_ns = *fd * 1000;
      const int before = duration_meter_.delay_frames();
      const int delay = duration_meter_.on_frame(fm.sequence, *fd * 1000);
      if (delay >= 0 && delay != before) {
        PT_INFO("camera control delay: frame durations show " << delay << " frames after the "
                                                              << "frame they were asked on");
      }
    }
    frame->control_delay_frames = duration_meter_.delay_frames();
    return NextStatus::kFrame;
  }

  void release(int64_t frame_duration_ns) override {
    if (!current_ || !running_) return;
    Request* req = current_;
    current_ = nullptr;
    req->reuse(Request::ReuseBuffers);
    const int64_t duration =
        frame_duration_ns > 0 ? frame_duration_ns : int64_t{cfg_.frame_duration_us} * 1000;
    duration_meter_.requested(current_sequence_, duration);
    set_controls(req, duration);
    camera_->queueRequest(req);
  }

  void set_exposure(uint32_t exposure_us, double gain) override {
    exposure_us_ = exposure_us;
    gain_ = gain;
    exposure_changed_ = true;
  }

 private:
  struct Mapping {
    uint8_t* base;
    std::size_t length;
    unsigned offset;
  };

  // Picks the camera id_ names; nullptr and *error when there is none. The
  // manager's camera list is a local here: it must not outlive the manager.
  std::shared_ptr<Camera> pick_camera(std::string* error) {
    const std::vector<std::shared_ptr<Camera>> cams = manager_->cameras();
    if (cams.empty()) {
      *error =
          "no camera found (libcamera lists none): check the ribbon cable, that the camera is "
          "enabled (dtoverlay=ov5647 or imx296 in config.txt) and that no other program holds it";
      return nullptr;
    }
    if (id_.empty()) return cams.front();
    if (id_.size() < 6 && std::all_of(id_.begin(), id_.end(), [](char c) {
          return std::isdigit(static_cast<unsigned char>(c)) != 0;
        })) {
      const std::size_t i = std::stoul(id_);
      if (i < cams.size()) return cams[i];
      *error =
          "camera index " + id_ + " out of range (" + std::to_string(cams.size()) + " cameras)";
      return nullptr;
    }
    std::shared_ptr<Camera> cam = manager_->get(id_);
    if (!cam) *error = "no camera with id '" + id_ + "'";
    return cam;
  }

  // camera.tuning_file for Raspberry Pi's ISP, through the variable its IPA
  // reads (an already set LIBCAMERA_RPI_TUNING_FILE wins). "": the sensor's
  // NoIR tuning when installed; "default": the IPA's own choice.
  void select_tuning_file() {
    if (cfg_.tuning_file == "default" || std::getenv("LIBCAMERA_RPI_TUNING_FILE")) return;
    std::string path = cfg_.tuning_file;
    if (path.empty()) {
      if (cfg_.sensor != "ov5647") return;  // IMX296: colour or mono tuning by its model
      path = std::string(kRpiTuningDir) + "ov5647_noir.json";
      if (::access(path.c_str(), R_OK) != 0) {
        PT_WARN("NoIR tuning " << path << " not found: the ISP uses its default tuning");
        return;
      }
    } else if (::access(path.c_str(), R_OK) != 0) {
      throw SourceError("camera.tuning_file " + path + " cannot be read");
    }
    ::setenv("LIBCAMERA_RPI_TUNING_FILE", path.c_str(), 0);
    PT_INFO("ISP tuning " << path);
  }

  template <typename T>
  bool supports(const Control<T>& id) const {
    return camera_->controls().count(&id) > 0;
  }
  uint32_t current_exposure_us() const { return exposure_us_ ? exposure_us_ : cfg_.exposure_us; }

  void set_controls(Request* req, int64_t duration_ns) {
    ControlList& c = req->controls();
    if (supports(controls::FrameDurationLimits)) lc::set_frame_duration(c, duration_ns);
    if (exposure_changed_ && supports(controls::ExposureTime)) {
      lc::set_manual_exposure(c, static_cast<int32_t>(exposure_us_), static_cast<float>(gain_));
      exposure_changed_ = false;
    }
  }

  void on_complete(Request* req) {
    if (req->status() == Request::RequestCancelled && !running_) return;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      done_.push_back(req);
    }
    cv_.notify_one();
  }

  std::string id_;
  CameraSourceConfig cfg_;
  SlotClockConfig slot_;
  SensorMode mode_;
  CameraModel model_;
  std::unique_ptr<CameraManager> manager_;
  std::shared_ptr<Camera> camera_;
  bool acquired_ = false;
  bool running_ = false;
  std::unique_ptr<CameraConfiguration> config_;
  Stream* stream_ = nullptr;
  int stride_ = 0;
  std::unique_ptr<FrameBufferAllocator> allocator_;
  std::vector<std::unique_ptr<Request>> requests_;
  std::map<FrameBuffer*, Mapping> maps_;
  std::mutex mutex_;
  std::condition_variable cv_;
  std::deque<Request*> done_;
  Request* current_ = nullptr;
  uint32_t current_sequence_ = 0;  // sensor sequence of the frame handed out last
  uint64_t error_frames_ = 0;      // frames whose buffer reported an error
  ControlDelayMeter duration_meter_;
  uint32_t exposure_us_ = 0;
  double gain_ = 0;
  bool exposure_changed_ = false;
};

}  // namespace

std::unique_ptr<FrameSource> make_libcamera_source(const std::string& id,
                                                   const CameraSourceConfig& config,
                                                   const SlotClockConfig& slot) {
  return std::make_unique<LibcameraSource>(id, config, slot);
}

}  // namespace pt::fw
