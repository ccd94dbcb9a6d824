#include "sources/libcamera_source.h"

#include <libcamera/camera.h>
#include <libcamera/camera_manager.h>
#include <libcamera/formats.h>
#include <libcamera/framebuffer_allocator.h>
#include <libcamera/request.h>
#include <libcamera/stream.h>
#include <sys/mman.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <map>
#include <mutex>

#include "log.h"
#include "sources/libcamera_compat.h"

namespace pt::fw {
namespace {

using namespace libcamera;

class LibcameraSource : public FrameSource {
 public:
  LibcameraSource(std::string id, CameraSourceConfig cfg)
      : id_(std::move(id)), cfg_(std::move(cfg)) {}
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
    manager_ = std::make_unique<CameraManager>();
    if (manager_->start() != 0) throw SourceError("libcamera camera manager failed to start");
    const auto cams = manager_->cameras();
    if (cams.empty()) {
      stop();
      throw SourceError(
          "no camera found (libcamera lists none): check the ribbon cable, that the camera is "
          "enabled (dtoverlay=ov5647 or imx296 in config.txt) and that no other program holds it");
    }
    if (id_.empty()) {
      camera_ = cams.front();
    } else if (std::all_of(id_.begin(), id_.end(), [](char c) {
                 return std::isdigit(static_cast<unsigned char>(c)) != 0;
               })) {
      const std::size_t i = std::stoul(id_);
      if (i >= cams.size()) {
        stop();
        throw SourceError("camera index " + id_ + " out of range (" + std::to_string(cams.size()) +
                          " cameras)");
      }
      camera_ = cams[i];
    } else {
      camera_ = manager_->get(id_);
      if (!camera_) {
        stop();
        throw SourceError("no camera with id '" + id_ + "'");
      }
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
    bool ok = false;
    for (const PixelFormat& f : {formats::R8, formats::YUV420}) {
      sc.pixelFormat = f;
      if (config_->validate() != CameraConfiguration::Invalid && sc.pixelFormat == f) {
        ok = true;
        break;
      }
    }
    if (!ok) {
      stop();
      throw SourceError("camera offers neither R8 nor YUV420 output");
    }
    if (sc.size.width != static_cast<unsigned>(cfg_.width) ||
        sc.size.height != static_cast<unsigned>(cfg_.height)) {
      stop();
      throw SourceError("camera cannot deliver " + std::to_string(cfg_.width) + "x" +
                        std::to_string(cfg_.height) + " (offers " + sc.size.toString() + ")");
    }
    if (camera_->configure(config_.get()) != 0) {
      stop();
      throw SourceError("camera refused the configuration " + sc.toString());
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
    lc::set_manual_exposure(start_controls,
                            static_cast<int32_t>(exposure_us_ ? exposure_us_ : cfg_.exposure_us),
                            static_cast<float>(gain_ > 0 ? gain_ : cfg_.analogue_gain));
    lc::set_frame_duration(start_controls, int64_t{cfg_.frame_duration_us} * 1000);
    if (camera_->start(&start_controls) != 0) {
      stop();
      throw SourceError("camera failed to start streaming");
    }
    running_ = true;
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
    if (req->status() != Request::RequestComplete) {
      *error = "camera request cancelled";
      release(0);
      return NextStatus::kBadFrame;
    }
    FrameBuffer* buffer = req->buffers().begin()->second;
    const Mapping& m = maps_.at(buffer);
    frame->image = ImageView{m.base + m.offset, cfg_.width, cfg_.height, stride_, 8, 255};
    const ControlList& md = req->metadata();
    frame->timestamp_ns = md.get(controls::SensorTimestamp).value_or(0);
    frame->exposure_us = static_cast<uint32_t>(md.get(controls::ExposureTime).value_or(0));
    frame->row_time_ns = 0;
    frame->surface = Surface{};
    frame->sequence = buffer->metadata().sequence;
    frame->name = std::to_string(frame->sequence);
    return NextStatus::kFrame;
  }

  void release(int64_t frame_duration_ns) override {
    if (!current_ || !running_) return;
    Request* req = current_;
    current_ = nullptr;
    req->reuse(Request::ReuseBuffers);
    set_controls(req, frame_duration_ns);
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

  void set_controls(Request* req, int64_t duration_ns) {
    ControlList& c = req->controls();
    lc::set_frame_duration(c,
                           duration_ns > 0 ? duration_ns : int64_t{cfg_.frame_duration_us} * 1000);
    if (exposure_changed_) {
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
  uint32_t exposure_us_ = 0;
  double gain_ = 0;
  bool exposure_changed_ = false;
};

}  // namespace

std::unique_ptr<FrameSource> make_libcamera_source(const std::string& id,
                                                   const CameraSourceConfig& config) {
  return std::make_unique<LibcameraSource>(id, config);
}

}  // namespace pt::fw
