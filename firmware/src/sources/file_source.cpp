#include "sources/file_source.h"

#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>

#include "log.h"
#include "monotonic_clock.h"

namespace pt::fw {

bool parse_source_spec(const std::string& text, SourceSpec* spec, std::string* error) {
  if (text.rfind("file:", 0) == 0) {
    spec->kind = SourceSpec::Kind::kFile;
    spec->arg = text.substr(5);
    if (spec->arg.empty()) {
      *error = "source file: needs a capture folder (file:DIR)";
      return false;
    }
    return true;
  }
  if (text == "sim" || text.rfind("sim:", 0) == 0) {
    spec->kind = SourceSpec::Kind::kSim;
    spec->arg = text.size() > 4 ? text.substr(4) : "";
    return true;
  }
  if (text.rfind("emissions:", 0) == 0) {
    spec->kind = SourceSpec::Kind::kEmissions;
    spec->arg = text.substr(10);
    if (spec->arg.empty()) {
      *error = "source emissions: needs an emission scene folder (emissions:DIR)";
      return false;
    }
    return true;
  }
  if (text == "libcamera" || text.rfind("libcamera:", 0) == 0) {
    spec->kind = SourceSpec::Kind::kLibcamera;
    spec->arg = text.size() > 10 ? text.substr(10) : "";
    return true;
  }
  *error = "unknown source '" + text + "' (file:DIR, sim[:DIR], emissions:DIR, libcamera[:ID])";
  return false;
}

std::size_t default_sim_preload_bytes() {
  constexpr std::size_t kCap = std::size_t{1} << 30;
  const long pages = ::sysconf(_SC_PHYS_PAGES), page = ::sysconf(_SC_PAGESIZE);
  if (pages <= 0 || page <= 0) return kCap / 16;
  return std::min(kCap, static_cast<std::size_t>(pages) / 16 * static_cast<std::size_t>(page));
}

namespace {
// Memory a decoded frame holds, bytes (pixels and depth; the side data is small).
std::size_t decoded_bytes(const CapturedFrame& f) {
  std::size_t n = sizeof(CapturedFrame) + f.image.bytes.size();
  if (f.surface.depth) n += sizeof(DepthMap) + f.surface.depth->z_steps.size() * sizeof(uint16_t);
  return n;
}
}  // namespace

FileSource::FileSource(std::string dir, double fps, bool loop, bool live_timestamps)
    : dir_(std::move(dir)),
      fps_(fps),
      loop_(loop),
      live_(live_timestamps),
      preload_bytes_(live_timestamps ? default_sim_preload_bytes() : 0) {}

std::string FileSource::name() const { return (live_ ? "sim:" : "file:") + dir_; }

void FileSource::start() {
  try {
    folder_ = std::make_unique<CaptureFolder>(CaptureFolder::open(dir_));
  } catch (const CaptureFolderError& e) {
    throw SourceError(std::string("capture folder unusable: ") + e.what());
  }
  ahead_.clear();
  std::size_t bytes = 0;
  while (ahead_.size() < folder_->size() && bytes < preload_bytes_) {
    Decoded d;
    try {
      d.frame = folder_->read(ahead_.size());
    } catch (const CaptureFolderError& e) {
      d.error = e.what();
    }
    const std::size_t n = decoded_bytes(d.frame);
    if (bytes + n > preload_bytes_) break;
    bytes += n;
    ahead_.push_back(std::move(d));
  }
  if (!ahead_.empty()) {
    PT_INFO(name() << ": " << ahead_.size() << " of " << folder_->size()
                   << " frames decoded ahead (" << (bytes >> 20) << " MiB)");
  }
  if (live_ && fps_ > 0 && ahead_.size() < folder_->size()) {
    PT_WARN(name() << ": " << folder_->size() - ahead_.size() << " of " << folder_->size()
                   << " frames are past the decode-ahead budget (" << (preload_bytes_ >> 20)
                   << " MiB) and are decoded when due, which can hold the stream up");
  }
  position_ = 0;
  next_due_ns_ = monotonic_now_ns();
  frame_duration_ns_ = fps_ > 0 ? static_cast<int64_t>(std::llround(1e9 / fps_)) : 0;
}

const CameraModel& FileSource::camera() const { return folder_->camera(); }

NextStatus FileSource::next(SourceFrame* frame, int, std::string* error) {
  const uint64_t size = folder_->size();
  if (size == 0 || (!loop_ && position_ >= size)) return NextStatus::kEnd;
  int64_t due_ns = 0;
  if (frame_duration_ns_ > 0) {
    sleep_until_ns(next_due_ns_);
    const int64_t now = monotonic_now_ns();
    const int64_t behind = (now - next_due_ns_) / frame_duration_ns_;  // whole periods
    const bool loses_frames = live_ && drop_after_frames_ > 0;         // a sensor's stream
    if (!loses_frames) {
      if (behind > 1) next_due_ns_ = now;  // fell behind, losing nothing: resync
    } else if (behind > drop_after_frames_) {
      uint64_t lost = static_cast<uint64_t>(behind);
      if (!loop_) lost = std::min(lost, size - 1 - position_);
      if (dropped_ == 0 && lost > 0) {
        PT_WARN(name() << ": the daemon fell " << behind
                       << " frames behind the stream; frames it misses are lost");
      }
      position_ += lost;
      dropped_ += lost;
      next_due_ns_ += static_cast<int64_t>(lost) * frame_duration_ns_;
    }
    due_ns = next_due_ns_;
    next_due_ns_ += frame_duration_ns_;
  }
  const std::size_t i = static_cast<std::size_t>(position_ % size);
  frame->sequence = static_cast<uint32_t>(position_++);
  const CapturedFrame* cf = &current_;
  if (i < ahead_.size()) {
    if (!ahead_[i].error.empty()) {
      *error = ahead_[i].error;
      return NextStatus::kBadFrame;
    }
    cf = &ahead_[i].frame;
  } else {
    try {
      current_ = folder_->read(i);
    } catch (const CaptureFolderError& e) {
      *error = e.what();
      return NextStatus::kBadFrame;
    }
  }
  frame->image = cf->image.view();
  frame->surface = cf->surface;
  frame->name = folder_->frame_name(i);
  frame->exposure_us = cf->exposure_us.value_or(0);
  frame->row_time_ns = cf->row_time_ns.value_or(0);
  if (live_) {
    frame->timestamp_ns = due_ns > 0 ? due_ns : monotonic_now_ns();
  } else if (!cf->timestamp_ns) {
    frame->timestamp_ns =
        static_cast<int64_t>(i) * (frame_duration_ns_ ? frame_duration_ns_ : 33333333);
  } else {
    frame->timestamp_ns = *cf->timestamp_ns;
  }
  return NextStatus::kFrame;
}

void FileSource::release(int64_t) {}

void FileSource::start_stream_at(int64_t module_ns) {
  if (frame_duration_ns_ > 0 && position_ == 0) next_due_ns_ = module_ns;
}

}  // namespace pt::fw
