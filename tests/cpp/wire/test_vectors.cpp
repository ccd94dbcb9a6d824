// Pinned test vectors: every tests/vectors/*.bin decodes to the values in its .json and
// (for valid ones) re-encodes to the same bytes; invalid ones give the stated error.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "patterntrack/wire.h"

namespace pt::wire {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

std::vector<uint8_t> read_bin(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}

json dots_json(const DotFrame& f) {
  json d = json::object();
  json pixels = json::array(), points = json::array(), intensity = json::array(),
       area = json::array(), quality = json::array();
  for (const Dot& x : f.dots) {
    pixels.push_back({double(x.u_px), double(x.v_px)});
    points.push_back({double(x.point_m[0]), double(x.point_m[1]), double(x.point_m[2])});
    intensity.push_back(double(x.intensity));
    area.push_back(x.area_px);
    quality.push_back(x.quality);
  }
  d["pixels"] = pixels;
  d["points"] = points;
  d["intensity"] = intensity;
  d["area"] = area;
  d["quality"] = quality;
  return d;
}

json lock_json(const LockLabel& l) {
  json bands = json::array();
  for (const LockBand& b : l.bands)
    bands.push_back({{"first_row_px", double(b.first_row_px)},
                     {"last_row_px", double(b.last_row_px)},
                     {"emitter", b.emitter},
                     {"emission_index", b.emission_index},
                     {"several", b.several}});
  return {{"emitter", l.emitter},
          {"emission_index", l.emission_index},
          {"predicted_start_ns", l.predicted_start_ns},
          {"caught", l.caught},
          {"locked", l.locked},
          {"bands", bands}};
}

// The same field names as the Python binding's to_dict().
json to_json(const Payload& p) {
  return std::visit(
      [](const auto& m) -> json {
        using T = std::decay_t<decltype(m)>;
        json j;
        if constexpr (std::is_same_v<T, DeviceInfo>) {
          j = {{"fw_major", m.fw_major},
               {"fw_minor", m.fw_minor},
               {"fw_patch", m.fw_patch},
               {"camera_model", m.camera_model},
               {"width_px", m.width_px},
               {"height_px", m.height_px},
               {"fisheye", m.fisheye},
               {"fx", m.fx},
               {"fy", m.fy},
               {"cx", m.cx},
               {"cy", m.cy},
               {"dist", m.dist},
               {"max_dots", m.max_dots}};
        } else if constexpr (std::is_same_v<T, DotFrame>) {
          j = {{"sequence", m.sequence},
               {"slot", m.slot},
               {"flags", m.flags},
               {"exposure_start_ns", m.exposure_start_ns},
               {"row_time_ns", m.row_time_ns},
               {"exposure_us", m.exposure_us},
               {"width_px", m.width_px},
               {"height_px", m.height_px}};
          j.update(dots_json(m));
          if (m.lock) j["lock"] = lock_json(*m.lock);
        } else if constexpr (std::is_same_v<T, Status>) {
          j = {{"module_time_ns", m.module_time_ns},
               {"frames_captured", m.frames_captured},
               {"frames_sent", m.frames_sent},
               {"frames_dropped", m.frames_dropped},
               {"auth_rejects", m.auth_rejects},
               {"frame_rate_hz", m.frame_rate_hz},
               {"temperature_c", m.temperature_valid ? json(m.temperature_c) : json(nullptr)},
               {"flags", m.flags}};
        } else if constexpr (std::is_same_v<T, Ack>) {
          j = {{"acked_type", static_cast<int>(m.acked_type)},
               {"code", static_cast<int>(m.code)},
               {"ref", m.ref}};
        } else if constexpr (std::is_same_v<T, TimeSyncResponse>) {
          j = {{"request_id", m.request_id},
               {"t1_host_ns", m.t1_host_ns},
               {"t2_module_ns", m.t2_module_ns},
               {"t3_module_ns", m.t3_module_ns}};
        } else if constexpr (std::is_same_v<T, TimeSyncRequest>) {
          j = {{"request_id", m.request_id}, {"t1_host_ns", m.t1_host_ns}};
        } else if constexpr (std::is_same_v<T, Config>) {
          j = {{"exposure_us", m.exposure_us},
               {"frame_rate_hz", m.frame_rate_hz},
               {"analog_gain", m.analog_gain},
               {"max_dots", m.max_dots},
               {"threshold_dn", m.threshold_dn},
               {"min_area_px", m.min_area_px},
               {"max_area_px", m.max_area_px},
               {"status_period_ms", m.status_period_ms},
               {"flags", m.flags}};
        } else if constexpr (std::is_same_v<T, Surface>) {
          j = {{"surface_id", m.surface_id}};
          if (m.kind == Surface::Kind::kPlane) {
            j["kind"] = "plane";
            j["n"] = m.n;
            j["d"] = m.d;
          } else {
            j["kind"] = "depth_grid";
            j["cols"] = m.cols;
            j["rows"] = m.rows;
            j["image_w"] = m.image_w;
            j["image_h"] = m.image_h;
            json z = json::array();
            for (float v : m.depth_m) z.push_back(double(v));
            j["depth_m"] = z;
          }
        } else if constexpr (std::is_same_v<T, SlotSchedule>) {
          j = {{"superframe_start_ns", m.superframe_start_ns},
               {"slot_duration_ns", m.slot_duration_ns},
               {"capture_slot", m.capture_slot},
               {"slot_owner", m.slot_owner}};
        } else if constexpr (std::is_same_v<T, CapturePlan>) {
          j = {{"mode", m.mode == CapturePlan::Mode::kOnly ? "only" : "all_except"},
               {"emitter_tracks", m.emitter_tracks}};
        }
        return j;
      },
      p);
}

std::vector<fs::path> vectors() {
  std::vector<fs::path> out;
  for (const auto& e : fs::directory_iterator(PT_TEST_VECTORS_DIR))
    if (e.path().extension() == ".bin") out.push_back(e.path());
  std::sort(out.begin(), out.end());
  return out;
}

TEST(WireVectors, DecodeToTheDescribedValuesAndReencodeToTheSameBytes) {
  const auto bins = vectors();
  ASSERT_GE(bins.size(), 12u) << PT_TEST_VECTORS_DIR;
  int valid = 0, invalid = 0;
  for (const auto& bin : bins) {
    SCOPED_TRACE(bin.filename().string());
    std::ifstream jf(fs::path(bin).replace_extension(".json"));
    ASSERT_TRUE(jf.good());
    const json desc = json::parse(jf);
    const auto bytes = read_bin(bin);
    if (desc.at("stream").get<bool>()) {
      // A stream capture: the deframer must find exactly the listed message types.
      Deframer d;
      std::vector<std::string> types;
      d.feed(bytes.data(), bytes.size(), [&](const uint8_t* m, std::size_t n) {
        const auto r = decode(m, n);
        types.push_back(r.ok() ? type_name(r.message.type()) : error_name(r.error));
      });
      EXPECT_EQ(json(types), desc.at("messages"));
      continue;
    }
    const DecodeResult r = decode(bytes);
    EXPECT_EQ(error_name(r.error), desc.at("error").get<std::string>());
    if (!r.ok()) {
      ++invalid;
      continue;
    }
    ++valid;
    EXPECT_EQ(type_name(r.message.type()), desc.at("type").get<std::string>());
    EXPECT_EQ(r.message.module_id, desc.at("module_id").get<uint64_t>());
    EXPECT_EQ(r.message.authenticated, desc.at("auth_counter").is_number());
    if (r.message.authenticated) {
      EXPECT_EQ(r.message.auth.counter, desc.at("auth_counter").get<uint64_t>());
    }
    EXPECT_EQ(to_json(r.message.payload), desc.at("fields"));
    std::vector<uint8_t> again;
    if (r.message.authenticated) {
      AuthKey key{};
      const auto hex = desc.at("auth_key_hex").get<std::string>();
      for (std::size_t i = 0; i < 32; ++i)
        key[i] = static_cast<uint8_t>(std::stoi(hex.substr(2 * i, 2), nullptr, 16));
      AuthSigner s(key, r.message.auth.counter);
      ASSERT_EQ(s.encode(r.message.module_id, r.message.payload, again), Error::kOk);
      AuthVerifier v(key, r.message.module_id, r.message.auth.counter - 1);
      EXPECT_EQ(v.verify(bytes.data(), bytes.size()), Error::kOk);
    } else {
      ASSERT_EQ(encode(r.message.module_id, r.message.payload, again), Error::kOk);
    }
    EXPECT_EQ(again, bytes);
  }
  EXPECT_GE(valid, 10);
  EXPECT_GE(invalid, 5);
}

}  // namespace
}  // namespace pt::wire
