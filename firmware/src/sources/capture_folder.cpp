#include "sources/capture_folder.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <sstream>

#include "png_io.h"

namespace pt::fw {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// A frame file name: the canonical index (6 digits zero-padded, more digits
// without a leading zero) and one of the frame suffixes.
bool parse_frame_file(const std::string& file, uint64_t* index, std::string* stem,
                      std::string* suffix) {
  static const char* const kSuffixes[] = {".depth.png", ".plane.json", ".png", ".json"};
  std::size_t digits = 0;
  while (digits < file.size() && std::isdigit(static_cast<unsigned char>(file[digits]))) ++digits;
  if (digits < 6 || digits > 19 || (digits > 6 && file[0] == '0')) return false;
  *suffix = file.substr(digits);
  if (std::none_of(std::begin(kSuffixes), std::end(kSuffixes),
                   [&](const char* s) { return *suffix == s; })) {
    return false;
  }
  *stem = file.substr(0, digits);
  *index = std::stoull(*stem);
  return true;
}

json read_json(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw CaptureFolderError(path.string() + ": cannot open");
  std::stringstream ss;
  ss << in.rdbuf();
  try {
    return json::parse(ss.str());
  } catch (const json::exception& e) {
    throw CaptureFolderError(path.string() + ": not valid JSON (" + e.what() + ")");
  }
}

Plane parse_plane(const json& j, const std::string& where) {
  if (!j.is_object() || !j.contains("n") || !j.contains("d") || !j["n"].is_array() ||
      j["n"].size() != 3 || !j["d"].is_number()) {
    throw CaptureFolderError(where + ": expected {\"n\": [nx, ny, nz], \"d\": d}");
  }
  Plane p;
  for (int i = 0; i < 3; ++i) {
    if (!j["n"][i].is_number()) throw CaptureFolderError(where + ": n has a non-number");
    p.n[i] = j["n"][i].get<double>();
  }
  p.d = j["d"].get<double>();
  if (!p.n.allFinite() || !std::isfinite(p.d)) {
    throw CaptureFolderError(where + ": 'n' must be 3 finite numbers and 'd' finite");
  }
  if (std::abs(p.n.norm() - 1.0) > 1e-6) {
    std::ostringstream ss;
    ss << where << ": 'n' must be a unit vector (|n| = " << p.n.norm() << ")";
    throw CaptureFolderError(ss.str());
  }
  return p;
}

}  // namespace

bool normalise_plane(Plane* plane, std::string* error) {
  const double norm = plane->n.norm();
  if (!plane->n.allFinite() || !std::isfinite(plane->d) || norm < 1e-9) {
    *error = "plane normal must be finite and non-zero, d finite";
    return false;
  }
  plane->n /= norm;
  plane->d /= norm;
  return true;
}

CaptureFolder CaptureFolder::open(const std::string& dir) {
  CaptureFolder f;
  f.dir_ = dir;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw CaptureFolderError(dir + ": not a directory");
  const fs::path cam = fs::path(dir) / "camera.json";
  if (!fs::exists(cam, ec)) throw CaptureFolderError(dir + ": no camera.json");
  try {
    f.camera_ = CameraModel::from_file(cam.string());
  } catch (const CameraModelError& e) {
    throw CaptureFolderError(e.what());
  }
  const fs::path frames = fs::path(dir) / "frames";
  if (!fs::is_directory(frames, ec)) throw CaptureFolderError(dir + ": no frames/ folder");
  std::map<uint64_t, std::pair<std::string, bool>> found;  // index -> name, has its PNG
  for (const auto& entry : fs::directory_iterator(frames, ec)) {
    const std::string file = entry.path().filename().string();
    if (file.empty() || file[0] == '.') continue;
    uint64_t index = 0;
    std::string stem, suffix;
    if (!parse_frame_file(file, &index, &stem, &suffix) || !entry.is_regular_file(ec)) {
      throw CaptureFolderError(
          (frames / file).string() +
          ": unexpected entry (frames/ holds NNNNNN.png, .depth.png, .plane.json and .json "
          "files only, docs/capture-folder.md)");
    }
    auto& slot = found[index];
    slot.first = stem;
    slot.second = slot.second || suffix == ".png";
  }
  if (ec) throw CaptureFolderError(frames.string() + ": cannot list (" + ec.message() + ")");
  if (found.empty()) throw CaptureFolderError(frames.string() + ": no NNNNNN.png frames");
  for (const auto& [index, slot] : found) {
    f.names_.push_back(slot.first);
    f.has_png_.push_back(slot.second);
  }
  return f;
}

CapturedFrame CaptureFolder::read(std::size_t i) const {
  if (i >= names_.size()) throw CaptureFolderError(dir_ + ": frame index out of range");
  CapturedFrame out;
  out.name = names_[i];
  const fs::path base = fs::path(dir_) / "frames";
  const fs::path png = base / (out.name + ".png");
  if (!has_png_[i]) {
    throw CaptureFolderError(png.string() + ": missing (its frame has other files but no image)");
  }
  try {
    out.image = read_png_mono(png.string());
  } catch (const PngError& e) {
    throw CaptureFolderError(e.what());
  }
  if (out.image.width != camera_.width() || out.image.height != camera_.height()) {
    throw CaptureFolderError(png.string() + ": size " + std::to_string(out.image.width) + "x" +
                             std::to_string(out.image.height) + " differs from camera.json " +
                             std::to_string(camera_.width()) + "x" +
                             std::to_string(camera_.height()));
  }
  std::error_code ec;
  const fs::path depth = base / (out.name + ".depth.png");
  if (fs::exists(depth, ec)) {
    Image d;
    try {
      d = read_png_mono(depth.string());
    } catch (const PngError& e) {
      throw CaptureFolderError(e.what());
    }
    if (d.bit_depth != 16) {
      throw CaptureFolderError(depth.string() + ": depth must be 16-bit greyscale millimetres");
    }
    if (d.width != out.image.width || d.height != out.image.height) {
      throw CaptureFolderError(
          depth.string() + ": size " + std::to_string(d.width) + "x" + std::to_string(d.height) +
          " is not the IR frame's " + std::to_string(out.image.width) + "x" +
          std::to_string(out.image.height) + " (depth must be registered to the IR frame)");
    }
    auto map = std::make_shared<DepthMap>();
    map->width = d.width;
    map->height = d.height;
    map->step_m = 1e-3f;  // the depth PNG holds millimetres
    const auto* mm = reinterpret_cast<const uint16_t*>(d.bytes.data());
    map->z_steps.assign(mm, mm + static_cast<std::size_t>(d.width) * d.height);
    out.surface.depth = std::move(map);
  }
  const fs::path plane = base / (out.name + ".plane.json");
  if (fs::exists(plane, ec)) out.surface.plane = parse_plane(read_json(plane), plane.string());
  const fs::path meta = base / (out.name + ".json");
  if (fs::exists(meta, ec)) {
    const json j = read_json(meta);
    if (!j.is_object()) {
      throw CaptureFolderError(meta.string() + ": frame metadata must be a JSON object");
    }
    auto seconds = [&](const char* k, double lo, double hi) -> std::optional<double> {
      auto it = j.find(k);
      if (it == j.end() || it->is_null()) return std::nullopt;
      if (!it->is_number() || !std::isfinite(it->get<double>())) {
        throw CaptureFolderError(meta.string() + ": '" + k + "' must be a finite number");
      }
      if (it->get<double>() < lo || it->get<double>() > hi) {
        throw CaptureFolderError(meta.string() + ": '" + k + "' out of range");
      }
      return it->get<double>();
    };
    if (auto it = j.find("index");
        it != j.end() && (!it->is_number() || it->get<double>() != std::stod(out.name))) {
      throw CaptureFolderError(meta.string() + ": 'index' is " + it->dump() +
                               ", the file name says " + std::to_string(std::stoull(out.name)));
    }
    if (auto t = seconds("timestamp_s", -9.2e9, 9.2e9)) {
      out.timestamp_ns = static_cast<int64_t>(std::llround(*t * 1e9));
    }
    if (auto t = seconds("exposure_s", 0, 1000)) {
      out.exposure_us = static_cast<uint32_t>(std::llround(*t * 1e6));
    }
    if (auto t = seconds("row_time_s", 0, 1)) {
      out.row_time_ns = static_cast<uint32_t>(std::llround(*t * 1e9));
    }
  }
  return out;
}

}  // namespace pt::fw
