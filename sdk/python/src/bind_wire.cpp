// Python binding of the wire codec (patterntrack._core.wire). Thin: the helpers that
// make it pleasant live in patterntrack/wire.py.
#include <pybind11/eval.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <cstring>
#include <string>

#include "bindings.h"
#include "patterntrack/wire.h"

namespace py = pybind11;

namespace pt::python {
namespace {

using namespace pt::wire;

py::bytes to_bytes(const std::vector<uint8_t>& v) {
  return py::bytes(reinterpret_cast<const char*>(v.data()), v.size());
}

std::string_view view(const py::bytes& b) {
  char* p = nullptr;
  Py_ssize_t n = 0;
  PyBytes_AsStringAndSize(b.ptr(), &p, &n);
  return {p, static_cast<std::size_t>(n)};
}
const uint8_t* data_of(std::string_view s) { return reinterpret_cast<const uint8_t*>(s.data()); }

AuthKey key_from(const py::bytes& b) {
  const auto s = view(b);
  if (s.size() != 32) throw py::value_error("auth key must be exactly 32 bytes");
  AuthKey k{};
  std::memcpy(k.data(), s.data(), 32);
  return k;
}

// Raised on encode failures; carries the Error code. Kept for the interpreter's life.
py::handle g_wire_error;

[[noreturn]] void raise(Error e, const std::string& what) {
  py::object exc = g_wire_error(what + ": " + error_name(e), e);
  PyErr_SetObject(g_wire_error.ptr(), exc.ptr());
  throw py::error_already_set();
}

py::array_t<double> pixels_of(const DotFrame& f) {
  py::array_t<double> a({static_cast<py::ssize_t>(f.dots.size()), py::ssize_t{2}});
  auto m = a.mutable_unchecked<2>();
  for (std::size_t i = 0; i < f.dots.size(); ++i) {
    m(i, 0) = f.dots[i].u_px;
    m(i, 1) = f.dots[i].v_px;
  }
  return a;
}
py::array_t<double> points_of(const DotFrame& f) {
  py::array_t<double> a({static_cast<py::ssize_t>(f.dots.size()), py::ssize_t{3}});
  auto m = a.mutable_unchecked<2>();
  for (std::size_t i = 0; i < f.dots.size(); ++i)
    for (int k = 0; k < 3; ++k) m(i, k) = f.dots[i].point_m[k];
  return a;
}
template <typename T, typename F>
py::array_t<T> column_of(const DotFrame& f, F get) {
  py::array_t<T> a(static_cast<py::ssize_t>(f.dots.size()));
  auto m = a.template mutable_unchecked<1>();
  for (std::size_t i = 0; i < f.dots.size(); ++i) m(i) = get(f.dots[i]);
  return a;
}

void set_dots(DotFrame& f, py::array_t<double, py::array::c_style | py::array::forcecast> pixels,
              py::array_t<double, py::array::c_style | py::array::forcecast> points,
              py::array_t<double, py::array::c_style | py::array::forcecast> intensity,
              py::array_t<int64_t, py::array::c_style | py::array::forcecast> area,
              py::array_t<int64_t, py::array::c_style | py::array::forcecast> quality) {
  if (pixels.ndim() != 2 || pixels.shape(1) != 2)
    throw py::value_error("pixels must have shape (N, 2)");
  const auto n = pixels.shape(0);
  if (points.ndim() != 2 || points.shape(0) != n || points.shape(1) != 3)
    throw py::value_error("points must have shape (N, 3) with N = len(pixels)");
  if (intensity.ndim() != 1 || intensity.shape(0) != n || area.ndim() != 1 || area.shape(0) != n ||
      quality.ndim() != 1 || quality.shape(0) != n)
    throw py::value_error("intensity, area and quality must have shape (N,)");
  if (static_cast<std::size_t>(n) > kMaxDots)
    throw py::value_error("a dot frame carries at most " + std::to_string(kMaxDots) + " dots");
  auto px = pixels.unchecked<2>();
  auto pt3 = points.unchecked<2>();
  auto in = intensity.unchecked<1>();
  auto ar = area.unchecked<1>();
  auto q = quality.unchecked<1>();
  std::vector<Dot> dots(static_cast<std::size_t>(n));
  for (py::ssize_t i = 0; i < n; ++i) {
    if (ar(i) < 0 || ar(i) > 65535) throw py::value_error("area must be in 0 .. 65535");
    if (q(i) < 0 || q(i) > 255) throw py::value_error("quality must be in 0 .. 255");
    Dot& d = dots[static_cast<std::size_t>(i)];
    d.u_px = static_cast<float>(px(i, 0));
    d.v_px = static_cast<float>(px(i, 1));
    for (int k = 0; k < 3; ++k) d.point_m[k] = static_cast<float>(pt3(i, k));
    d.intensity = static_cast<float>(in(i));
    d.area_px = static_cast<uint16_t>(ar(i));
    d.quality = static_cast<uint8_t>(q(i));
  }
  f.dots = std::move(dots);
}

CapturePlan::Mode capture_plan_mode(const std::string& mode) {
  if (mode == "all_except") return CapturePlan::Mode::kAllExcept;
  if (mode == "only") return CapturePlan::Mode::kOnly;
  throw py::value_error("capture plan mode must be 'all_except' or 'only', not '" + mode + "'");
}

}  // namespace

void bind_wire(py::module_& parent) {
  py::module_ m =
      parent.def_submodule("wire", "Wire protocol v2 codec (see sdk/wire/PROTOCOL.md).");

  py::enum_<MsgType>(m, "MsgType")
      .value("DEVICE_INFO", MsgType::kDeviceInfo)
      .value("DOT_FRAME", MsgType::kDotFrame)
      .value("STATUS", MsgType::kStatus)
      .value("ACK", MsgType::kAck)
      .value("TIME_SYNC_RESPONSE", MsgType::kTimeSyncResponse)
      .value("CONFIG", MsgType::kConfig)
      .value("SURFACE", MsgType::kSurface)
      .value("SLOT_SCHEDULE", MsgType::kSlotSchedule)
      .value("TIME_SYNC_REQUEST", MsgType::kTimeSyncRequest)
      .value("CAPTURE_PLAN", MsgType::kCapturePlan);

  py::enum_<Error>(m, "Error")
      .value("OK", Error::kOk)
      .value("TRUNCATED", Error::kTruncated)
      .value("TOO_LARGE", Error::kTooLarge)
      .value("BAD_MAGIC", Error::kBadMagic)
      .value("BAD_VERSION", Error::kBadVersion)
      .value("UNKNOWN_TYPE", Error::kUnknownType)
      .value("BAD_LENGTH", Error::kBadLength)
      .value("BAD_HEADER_CRC", Error::kBadHeaderCrc)
      .value("BAD_CRC", Error::kBadCrc)
      .value("BAD_FIELD", Error::kBadField)
      .value("OUT_OF_RANGE", Error::kOutOfRange)
      .value("AUTH_MISSING", Error::kAuthMissing)
      .value("AUTH_BAD_TAG", Error::kAuthBadTag)
      .value("AUTH_REPLAY", Error::kAuthReplay)
      .value("WRONG_MODULE", Error::kWrongModule)
      .value("FRAGMENT", Error::kFragment)
      .value("REJECTED", Error::kRejected);
  m.def("error_name", &error_name);
  m.def("type_name", &type_name);
  m.def("requires_auth", &requires_auth);

  // WireError(message, code): a ValueError subclass defined in Python so it can carry .code.
  py::dict ns;
  ns["ValueError"] = py::handle(PyExc_ValueError);
  py::exec(R"(
class WireError(ValueError):
    """A wire message could not be encoded or decoded; .code is a wire.Error."""
    def __init__(self, message, code):
        super().__init__(message)
        self.code = code
)",
           ns, ns);
  g_wire_error = py::object(ns["WireError"]).release();
  g_wire_error.attr("__module__") = "patterntrack.wire";
  m.attr("WireError") = g_wire_error;

  m.attr("PROTOCOL_VERSION") = kProtocolVersion;
  m.attr("HEADER_BYTES") = kHeaderBytes;
  m.attr("CRC_BYTES") = kCrcBytes;
  m.attr("AUTH_BYTES") = kAuthBytes;
  m.attr("MAX_MESSAGE_BYTES") = kMaxMessageBytes;
  m.attr("DOT_BYTES") = kDotBytes;
  m.attr("MAX_DOTS") = kMaxDots;
  m.attr("MAX_SLOTS") = kMaxSlots;
  m.attr("MAX_DEPTH_CELLS") = kMaxDepthCells;
  m.attr("HID_REPORT_SMALL") = kHidReportSmall;
  m.attr("HID_REPORT_LARGE") = kHidReportLarge;
  m.def("dot_frame_message_bytes", &dot_frame_message_bytes, py::arg("n_dots"));
  m.def("labelled_dot_frame_message_bytes", &labelled_dot_frame_message_bytes, py::arg("n_dots"),
        py::arg("n_bands"));
  m.attr("MAX_LOCK_BANDS") = kMaxLockBands;

  py::class_<DeviceInfo>(m, "DeviceInfo", "Module identity and camera intrinsics (pixels).")
      .def(py::init<>())
      .def_readwrite("fw_major", &DeviceInfo::fw_major)
      .def_readwrite("fw_minor", &DeviceInfo::fw_minor)
      .def_readwrite("fw_patch", &DeviceInfo::fw_patch)
      .def_readwrite("camera_model", &DeviceInfo::camera_model)
      .def_readwrite("width_px", &DeviceInfo::width_px)
      .def_readwrite("height_px", &DeviceInfo::height_px)
      .def_readwrite("fisheye", &DeviceInfo::fisheye)
      .def_readwrite("fx", &DeviceInfo::fx)
      .def_readwrite("fy", &DeviceInfo::fy)
      .def_readwrite("cx", &DeviceInfo::cx)
      .def_readwrite("cy", &DeviceInfo::cy)
      .def_readwrite("dist", &DeviceInfo::dist)
      .def_readwrite("max_dots", &DeviceInfo::max_dots);

  py::class_<LockBand>(m, "LockBand",
                       "One emission band: dots with v in [first_row_px, last_row_px] were lit "
                       "by one pulse of emitter track `emitter` (0: none tracked).")
      .def(py::init<>())
      .def_readwrite("first_row_px", &LockBand::first_row_px)
      .def_readwrite("last_row_px", &LockBand::last_row_px)
      .def_readwrite("emitter", &LockBand::emitter)
      .def_readwrite("emission_index", &LockBand::emission_index)
      .def_readwrite("several", &LockBand::several);

  py::class_<LockLabel>(m, "LockLabel",
                        "The passive lock's label of a frame: emitter track steered at (0: "
                        "sweeping), emission index, predicted pulse start (module ns), caught, "
                        "locked, and the frame's bands.")
      .def(py::init<>())
      .def_readwrite("emitter", &LockLabel::emitter)
      .def_readwrite("emission_index", &LockLabel::emission_index)
      .def_readwrite("predicted_start_ns", &LockLabel::predicted_start_ns)
      .def_readwrite("caught", &LockLabel::caught)
      .def_readwrite("locked", &LockLabel::locked)
      .def_readwrite("bands", &LockLabel::bands);

  py::class_<DotFrame>(m, "DotFrame",
                       "One captured frame's dots. Arrays: pixels (N, 2) px, points (N, 3) "
                       "metres in the module IR camera frame, intensity (N,) DN, area (N,) px, "
                       "quality (N,) DotQuality bits.")
      .def(py::init<>())
      .def_readwrite("module_id", &DotFrame::module_id)
      .def_readwrite("sequence", &DotFrame::sequence)
      .def_readwrite("slot", &DotFrame::slot)
      .def_readwrite("exposure_start_ns", &DotFrame::exposure_start_ns,
                     "module clock, first row's exposure start")
      .def_readwrite("row_time_ns", &DotFrame::row_time_ns)
      .def_readwrite("exposure_us", &DotFrame::exposure_us)
      .def_readwrite("flags", &DotFrame::flags)
      .def_readwrite("width_px", &DotFrame::width_px)
      .def_readwrite("height_px", &DotFrame::height_px)
      .def_property_readonly("pixels", &pixels_of)
      .def_property_readonly("points", &points_of)
      .def_property_readonly("intensity",
                             [](const DotFrame& f) {
                               return column_of<double>(f,
                                                        [](const Dot& d) { return d.intensity; });
                             })
      .def_property_readonly("area",
                             [](const DotFrame& f) {
                               return column_of<uint16_t>(f,
                                                          [](const Dot& d) { return d.area_px; });
                             })
      .def_property_readonly("quality",
                             [](const DotFrame& f) {
                               return column_of<uint8_t>(f, [](const Dot& d) { return d.quality; });
                             })
      .def("set_dots", &set_dots, py::arg("pixels"), py::arg("points"), py::arg("intensity"),
           py::arg("area"), py::arg("quality"), "Replace the dots from arrays (shapes as above).")
      .def_readwrite("lock", &DotFrame::lock,
                     "LockLabel of a free-running-emitter frame (wire version 2), else None")
      .def_property_readonly(
          "dot_bands",
          [](const DotFrame& f) {
            py::array_t<int32_t> out(static_cast<py::ssize_t>(f.dots.size()));
            auto o = out.mutable_unchecked<1>();
            for (std::size_t i = 0; i < f.dots.size(); ++i)
              o(static_cast<py::ssize_t>(i)) = f.lock ? band_of_row(*f.lock, f.dots[i].v_px) : -1;
            return out;
          },
          "(N,) index into lock.bands of each dot's band, -1: none")
      .def("__len__", [](const DotFrame& f) { return f.dots.size(); });

  py::class_<Status>(m, "Status")
      .def(py::init<>())
      .def_readwrite("module_time_ns", &Status::module_time_ns)
      .def_readwrite("frames_captured", &Status::frames_captured)
      .def_readwrite("frames_sent", &Status::frames_sent)
      .def_readwrite("frames_dropped", &Status::frames_dropped)
      .def_readwrite("auth_rejects", &Status::auth_rejects)
      .def_readwrite("frame_rate_hz", &Status::frame_rate_hz)
      .def_property(
          "temperature_c",
          [](const Status& s) -> py::object {
            if (!s.temperature_valid) return py::none();
            return py::float_(s.temperature_c);
          },
          [](Status& s, py::object v) {
            s.temperature_valid = !v.is_none();
            s.temperature_c = v.is_none() ? 0.0 : v.cast<double>();
          },
          "SoC temperature in degrees C, None when unknown")
      .def_readwrite("flags", &Status::flags);

  py::class_<Ack>(m, "Ack")
      .def(py::init<>())
      .def(py::init([](MsgType t, Error code, uint64_t ref) {
             return Ack{t, code, ref};
           }),
           py::arg("acked_type"), py::arg("code") = Error::kOk, py::arg("ref") = 0)
      .def_readwrite("acked_type", &Ack::acked_type)
      .def_readwrite("code", &Ack::code)
      .def_readwrite("ref", &Ack::ref);

  py::class_<TimeSyncRequest>(m, "TimeSyncRequest")
      .def(py::init<>())
      .def(py::init([](uint32_t id, int64_t t1) {
             return TimeSyncRequest{id, t1};
           }),
           py::arg("request_id"), py::arg("t1_host_ns"))
      .def_readwrite("request_id", &TimeSyncRequest::request_id)
      .def_readwrite("t1_host_ns", &TimeSyncRequest::t1_host_ns);

  py::class_<TimeSyncResponse>(m, "TimeSyncResponse")
      .def(py::init<>())
      .def_readwrite("request_id", &TimeSyncResponse::request_id)
      .def_readwrite("t1_host_ns", &TimeSyncResponse::t1_host_ns)
      .def_readwrite("t2_module_ns", &TimeSyncResponse::t2_module_ns)
      .def_readwrite("t3_module_ns", &TimeSyncResponse::t3_module_ns);

  py::class_<Config>(m, "Config")
      .def(py::init<>())
      .def_readwrite("exposure_us", &Config::exposure_us)
      .def_readwrite("frame_rate_hz", &Config::frame_rate_hz)
      .def_readwrite("analog_gain", &Config::analog_gain)
      .def_readwrite("max_dots", &Config::max_dots)
      .def_readwrite("threshold_dn", &Config::threshold_dn)
      .def_readwrite("min_area_px", &Config::min_area_px)
      .def_readwrite("max_area_px", &Config::max_area_px)
      .def_readwrite("status_period_ms", &Config::status_period_ms)
      .def_readwrite("flags", &Config::flags);

  py::class_<Surface>(m, "Surface",
                      "Plane n.x = d (unit n, d metres) or a depth grid (z metres, 0 = none) "
                      "in the module IR camera frame.")
      .def(py::init<>())
      .def_property(
          "kind",
          [](const Surface& s) { return s.kind == Surface::Kind::kPlane ? "plane" : "depth_grid"; },
          [](Surface& s, const std::string& k) {
            if (k == "plane")
              s.kind = Surface::Kind::kPlane;
            else if (k == "depth_grid")
              s.kind = Surface::Kind::kDepthGrid;
            else
              throw py::value_error("surface kind must be 'plane' or 'depth_grid'");
          })
      .def_readwrite("surface_id", &Surface::surface_id)
      .def_readwrite("n", &Surface::n)
      .def_readwrite("d", &Surface::d)
      .def_readwrite("cols", &Surface::cols)
      .def_readwrite("rows", &Surface::rows)
      .def_readwrite("image_w", &Surface::image_w)
      .def_readwrite("image_h", &Surface::image_h)
      .def_readwrite("depth_m", &Surface::depth_m, "row-major cols * rows depths, metres");

  py::class_<SlotSchedule>(m, "SlotSchedule")
      .def(py::init<>())
      .def_readwrite("superframe_start_ns", &SlotSchedule::superframe_start_ns)
      .def_readwrite("slot_duration_ns", &SlotSchedule::slot_duration_ns)
      .def_readwrite("capture_slot", &SlotSchedule::capture_slot)
      .def_property(
          "slot_owner", [](const SlotSchedule& s) { return s.slot_owner; },
          [](SlotSchedule& s, const std::vector<uint64_t>& owners) {
            if (owners.empty() || owners.size() > kMaxSlots)
              throw py::value_error("a superframe has 1 .. 16 slots");
            s.slot_owner = owners;
            s.slot_count = static_cast<uint8_t>(owners.size());
          },
          "device id emitting in each slot (0 = unused); its length is the slot count")
      .def_property_readonly("slot_count", [](const SlotSchedule& s) { return s.slot_count; });

  py::class_<CapturePlan>(m, "CapturePlan",
                          "Which emitter tracks a free-running module spends its frames on.")
      .def(py::init<>())
      .def(py::init([](const std::string& mode, const std::vector<uint32_t>& tracks) {
             CapturePlan p;
             p.mode = capture_plan_mode(mode);
             p.emitter_tracks = tracks;
             return p;
           }),
           py::arg("mode"), py::arg("emitter_tracks"))
      .def_property(
          "mode",
          [](const CapturePlan& p) {
            return p.mode == CapturePlan::Mode::kOnly ? "only" : "all_except";
          },
          [](CapturePlan& p, const std::string& mode) { p.mode = capture_plan_mode(mode); },
          "'all_except': every emitter seen but the listed; 'only': the listed ones")
      .def_readwrite("emitter_tracks", &CapturePlan::emitter_tracks,
                     "the module's emitter track ids (its lock labels), each >= 1");

  py::class_<Message>(m, "Message")
      .def_readonly("module_id", &Message::module_id)
      .def_readonly("payload", &Message::payload)
      .def_property_readonly("type", &Message::type)
      .def_readonly("authenticated", &Message::authenticated)
      .def_property_readonly("auth_counter", [](const Message& msg) -> py::object {
        if (!msg.authenticated) return py::none();
        return py::int_(msg.auth.counter);
      });

  m.def(
      "encode",
      [](uint64_t module_id, const Payload& payload) {
        std::vector<uint8_t> out;
        if (Error e = encode(module_id, payload, out); e != Error::kOk) raise(e, "encode");
        return to_bytes(out);
      },
      py::arg("module_id"), py::arg("payload"),
      "Encode one message (no auth trailer) to bytes; raises WireError.");
  m.def(
      "decode_result",
      [](const py::bytes& data) -> std::pair<Error, py::object> {
        const auto s = view(data);
        DecodeResult r = decode(data_of(s), s.size());
        if (!r.ok()) return {r.error, py::none()};
        return {Error::kOk, py::cast(std::move(r.message))};
      },
      py::arg("data"), "Decode one message: (Error, Message or None). Never raises on bad bytes.");

  m.def(
      "hmac_sha256",
      [](const py::bytes& key, const py::bytes& data) {
        const auto s = view(data);
        const auto tag = hmac_sha256(key_from(key), data_of(s), s.size());
        return py::bytes(reinterpret_cast<const char*>(tag.data()), tag.size());
      },
      py::arg("key"), py::arg("data"));
  m.def("crc16_ccitt", [](const py::bytes& d) {
    const auto s = view(d);
    return crc16_ccitt(data_of(s), s.size());
  });
  m.def("crc32c", [](const py::bytes& d) {
    const auto s = view(d);
    return crc32c(data_of(s), s.size());
  });

  py::class_<AuthSigner>(m, "AuthSigner", "Host side: signs messages that change the module.")
      .def(py::init(
               [](const py::bytes& key, uint64_t next) { return AuthSigner(key_from(key), next); }),
           py::arg("key"), py::arg("next_counter"))
      .def(
          "encode",
          [](AuthSigner& s, uint64_t module_id, const Payload& payload) {
            std::vector<uint8_t> out;
            if (Error e = s.encode(module_id, payload, out); e != Error::kOk) raise(e, "sign");
            return to_bytes(out);
          },
          py::arg("module_id"), py::arg("payload"))
      .def_property_readonly("next_counter", &AuthSigner::next_counter);

  py::class_<AuthVerifier>(m, "AuthVerifier", "Module side: checks host messages.")
      .def(py::init([](const py::bytes& key, uint64_t module_id, uint64_t last) {
             return AuthVerifier(key_from(key), module_id, last);
           }),
           py::arg("key"), py::arg("module_id"), py::arg("last_counter") = 0)
      .def(
          "verify",
          [](AuthVerifier& v, const py::bytes& data) {
            const auto s = view(data);
            return v.verify(data_of(s), s.size());
          },
          py::arg("data"), "Returns Error.OK or why the message is refused.")
      .def_property_readonly("last_counter", &AuthVerifier::last_counter)
      .def_property_readonly("rejects", &AuthVerifier::rejects);

  py::class_<Deframer>(m, "Deframer", "Finds messages in a byte stream (serial, files).")
      .def(py::init<>())
      .def(
          "feed",
          [](Deframer& d, const py::bytes& data) {
            const auto s = view(data);
            py::list out;
            d.feed(data_of(s), s.size(), [&out](const uint8_t* p, std::size_t n) {
              out.append(py::bytes(reinterpret_cast<const char*>(p), n));
            });
            return out;
          },
          py::arg("data"), "Feed bytes; returns the complete, CRC-checked messages found.")
      .def("reset", &Deframer::reset)
      .def_property_readonly("buffered", &Deframer::buffered)
      .def_property_readonly("messages", &Deframer::messages)
      .def_property_readonly("skipped_bytes", &Deframer::skipped_bytes)
      .def_property_readonly("crc_errors", &Deframer::crc_errors);

  m.def(
      "fragment_hid",
      [](const py::bytes& msg, std::size_t report_size) {
        const auto s = view(msg);
        std::vector<std::vector<uint8_t>> reports;
        if (Error e = fragment_hid(data_of(s), s.size(), report_size, reports); e != Error::kOk)
          raise(e, "fragment_hid");
        py::list out;
        for (const auto& r : reports) out.append(to_bytes(r));
        return out;
      },
      py::arg("message"), py::arg("report_size") = kHidReportSmall);

  py::class_<HidReassembler>(m, "HidReassembler")
      .def(py::init<std::size_t>(), py::arg("report_size") = kHidReportSmall)
      .def(
          "feed",
          [](HidReassembler& r, const py::bytes& report) -> std::pair<Error, py::object> {
            const auto s = view(report);
            bool complete = false;
            std::vector<uint8_t> msg;
            const Error e = r.feed(data_of(s), s.size(), complete, msg);
            if (e == Error::kOk && complete) return {e, to_bytes(msg)};
            return {e, py::none()};
          },
          py::arg("report"),
          "Feed one report: (Error, message bytes when this report completed one, else None).")
      .def("reset", &HidReassembler::reset)
      .def_property_readonly("report_size", &HidReassembler::report_size)
      .def_property_readonly("dropped", &HidReassembler::dropped);

  m.def("answer_time_sync", &answer_time_sync, py::arg("request"), py::arg("t2_module_ns"),
        py::arg("t3_module_ns"));

  py::class_<ClockEstimate>(m, "ClockEstimate")
      .def_readonly("valid", &ClockEstimate::valid)
      .def_readonly("offset_ns", &ClockEstimate::offset_ns, "module - host at ref_host_ns")
      .def_readonly("drift", &ClockEstimate::drift, "dimensionless, 1e-6 = 1 ppm")
      .def_readonly("ref_host_ns", &ClockEstimate::ref_host_ns)
      .def_readonly("drift_fitted", &ClockEstimate::drift_fitted)
      .def_readonly("drift_uncertainty", &ClockEstimate::drift_uncertainty)
      .def_readonly("first_host_ns", &ClockEstimate::first_host_ns)
      .def_readonly("last_host_ns", &ClockEstimate::last_host_ns)
      .def_readonly("bound_ns", &ClockEstimate::bound_ns)
      .def_readonly("min_delay_ns", &ClockEstimate::min_delay_ns)
      .def_readonly("samples", &ClockEstimate::samples);

  py::class_<ClockSync>(m, "ClockSync",
                        "Module-to-host clock offset and drift from four-timestamp exchanges.")
      .def(py::init<std::size_t, double>(), py::arg("window") = 32, py::arg("keep_fraction") = 0.5)
      .def(
          "add",
          [](ClockSync& c, int64_t t1, int64_t t2, int64_t t3, int64_t t4) {
            return c.add(TimeSample{t1, t2, t3, t4});
          },
          py::arg("t1"), py::arg("t2"), py::arg("t3"), py::arg("t4"),
          "Add one exchange (ns); False if its timestamps are not causal.")
      .def("reset", &ClockSync::reset)
      .def_property_readonly("estimate", &ClockSync::estimate)
      .def(
          "module_to_host",
          [](const ClockSync& c, int64_t module_ns) {
            if (!c.estimate().valid) throw py::value_error("clock sync has no exchange yet");
            double err = 0;
            const int64_t h = c.module_to_host(module_ns, &err);
            return std::make_pair(h, err);
          },
          py::arg("module_ns"), "(host_ns, error_bound_ns)")
      .def(
          "host_to_module",
          [](const ClockSync& c, int64_t host_ns) {
            if (!c.estimate().valid) throw py::value_error("clock sync has no exchange yet");
            double err = 0;
            const int64_t mod = c.host_to_module(host_ns, &err);
            return std::make_pair(mod, err);
          },
          py::arg("host_ns"), "(module_ns, error_bound_ns)")
      .def_readonly_static("WANDER", &ClockSync::kWander);
}

}  // namespace pt::python
