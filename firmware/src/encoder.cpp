#include "encoder.h"

#include <cmath>
#include <nlohmann/json.hpp>

#include "patterntrack/wire/codec.h"
#include "patterntrack/wire/hid.h"
#include "patterntrack/wire/stream.h"

namespace pt::fw {
namespace {

using nlohmann::json;

double round_to(double v, double step) { return std::round(v / step) * step; }

Unit line(const std::string& text) {
  Unit u(text.begin(), text.end());
  u.push_back('\n');
  return u;
}

class JsonlEncoder : public FrameEncoder {
 public:
  bool encode_frame(const DotFrame& frame, std::vector<Unit>* units, std::string*) override {
    units->push_back(line(dot_frame_json(frame)));
    return true;
  }
  bool encode_message(uint64_t module_id, const wire::Payload& payload, std::vector<Unit>* units,
                      std::string*) override {
    if (const auto* s = std::get_if<wire::Status>(&payload)) {
      json j = {{"type", "status"},
                {"module_id", module_id},
                {"module_time_ns", s->module_time_ns},
                {"frames_captured", s->frames_captured},
                {"frames_sent", s->frames_sent},
                {"frames_dropped", s->frames_dropped},
                {"auth_rejects", s->auth_rejects},
                {"frame_rate_hz", s->frame_rate_hz},
                {"flags", s->flags}};
      units->push_back(line(j.dump()));
    }
    return true;
  }
};

class WireEncoder : public FrameEncoder {
 public:
  WireEncoder(WireFraming framing, std::size_t report) : framing_(framing), report_(report) {}

  bool encode_frame(const DotFrame& frame, std::vector<Unit>* units, std::string* error) override {
    Unit msg;
    const wire::Error e = wire::encode_dot_frame(frame, msg);
    if (e != wire::Error::kOk) {
      *error = std::string("wire encode of dot frame failed: ") + wire::error_name(e);
      return false;
    }
    return emit(msg, units, error);
  }
  bool encode_message(uint64_t module_id, const wire::Payload& payload, std::vector<Unit>* units,
                      std::string* error) override {
    Unit msg;
    const wire::Error e = wire::encode(module_id, payload, msg);
    if (e != wire::Error::kOk) {
      *error = std::string("wire encode failed: ") + wire::error_name(e);
      return false;
    }
    return emit(msg, units, error);
  }

 private:
  bool emit(const Unit& msg, std::vector<Unit>* units, std::string* error) {
    switch (framing_) {
      case WireFraming::kDatagram:
        units->push_back(msg);
        return true;
      case WireFraming::kStream: {
        Unit framed;
        const wire::Error e = wire::frame_for_stream(msg.data(), msg.size(), framed);
        if (e != wire::Error::kOk) {
          *error = std::string("stream framing failed: ") + wire::error_name(e);
          return false;
        }
        units->push_back(std::move(framed));
        return true;
      }
      case WireFraming::kHid: {
        const wire::Error e = wire::fragment_hid(msg.data(), msg.size(), report_, *units);
        if (e != wire::Error::kOk) {
          *error = std::string("HID fragmentation failed: ") + wire::error_name(e);
          return false;
        }
        return true;
      }
    }
    return false;
  }
  WireFraming framing_;
  std::size_t report_;
};

}  // namespace

std::string dot_frame_json(const DotFrame& frame) {
  json dots = json::array();
  for (const Dot& d : frame.dots) {
    json p = nullptr;
    if (d.quality & kDotLifted) {
      p = json::array({round_to(d.point_m[0], 1e-6), round_to(d.point_m[1], 1e-6),
                       round_to(d.point_m[2], 1e-6)});
    }
    dots.push_back({{"u", round_to(d.u_px, 1e-4)},
                    {"v", round_to(d.v_px, 1e-4)},
                    {"point", p},
                    {"intensity", round_to(d.intensity, 1e-3)},
                    {"area", d.area_px},
                    {"quality", d.quality}});
  }
  json j = {{"type", "dot_frame"},
            {"module_id", frame.module_id},
            {"sequence", frame.sequence},
            {"slot", frame.slot},
            {"exposure_start_ns", frame.exposure_start_ns},
            {"row_time_ns", frame.row_time_ns},
            {"exposure_us", frame.exposure_us},
            {"flags", frame.flags},
            {"width", frame.width_px},
            {"height", frame.height_px},
            {"dots", std::move(dots)}};
  if (frame.lock) {
    const LockLabel& l = *frame.lock;
    json bands = json::array();
    for (const LockBand& b : l.bands)
      bands.push_back({{"first_row", round_to(b.first_row_px, 1e-4)},
                       {"last_row", round_to(b.last_row_px, 1e-4)},
                       {"emitter", b.emitter},
                       {"emission_index", b.emission_index},
                       {"several", b.several}});
    j["lock"] = {{"emitter", l.emitter},
                 {"emission_index", l.emission_index},
                 {"predicted_start_ns", l.predicted_start_ns},
                 {"caught", l.caught},
                 {"locked", l.locked},
                 {"bands", std::move(bands)}};
  }
  return j.dump();
}

std::unique_ptr<FrameEncoder> make_jsonl_encoder() { return std::make_unique<JsonlEncoder>(); }

std::unique_ptr<FrameEncoder> make_wire_encoder(WireFraming framing, std::size_t hid_report_bytes) {
  return std::make_unique<WireEncoder>(framing, hid_report_bytes);
}

}  // namespace pt::fw
