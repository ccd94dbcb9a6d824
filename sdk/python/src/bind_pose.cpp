// Bindings for the pose estimator, tracker and device models (sdk/pose).
// Thin: numpy in and out, input checked here, the GIL released while solving.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <cstdint>
#include <memory>
#include <mutex>
#include <sstream>
#include <unordered_map>
#include <variant>

#include "bindings.h"
#include "patterntrack/pattern_model.h"
#include "patterntrack/pose/device_model.h"
#include "patterntrack/pose/pose_estimator.h"
#include "patterntrack/pose/pose_options.h"
#include "patterntrack/pose/tracker.h"

namespace py = pybind11;

namespace pt::python {
namespace {

using pose::PoseEstimate;
using pose::PoseEstimator;
using pose::Rigid;
using pose::Tracker;
using Points = py::array_t<double, py::array::c_style | py::array::forcecast>;

// (N, 3) float array -> 3 x N matrix; ValueError on wrong shape, empty or non-finite input.
Eigen::Matrix3Xd to_points(const py::handle& obj) {
  Points a;
  try {
    a = Points::ensure(obj);
  } catch (const py::error_already_set&) {
    throw py::value_error("points: expected an (N, 3) array of float64 metres");
  }
  if (!a) throw py::value_error("points: expected an (N, 3) array of float64 metres");
  std::ostringstream shape;
  shape << "(";
  for (py::ssize_t i = 0; i < a.ndim(); ++i) shape << (i ? ", " : "") << a.shape(i);
  shape << (a.ndim() == 1 ? ",)" : ")");
  if (a.ndim() != 2 || a.shape(1) != 3)
    throw py::value_error("points: expected shape (N, 3), got " + shape.str());
  if (a.shape(0) == 0) throw py::value_error("points: empty array (0 dots)");
  const auto r = a.unchecked<2>();
  Eigen::Matrix3Xd P(3, a.shape(0));
  for (py::ssize_t i = 0; i < a.shape(0); ++i)
    for (int k = 0; k < 3; ++k) {
      const double v = r(i, k);
      if (!std::isfinite(v))
        throw py::value_error("points: row " + std::to_string(i) + " is not finite (NaN or inf)");
      P(k, i) = v;
    }
  return P;
}

// --- options (patterntrack.PoseOptions, from the table in pose_options.h) ---

// Sets one field from a Python value; ValueError naming the field on a non-number or a
// value outside its limits.
void set_field(const pose::OptionField& f, pose::PoseOptions& o, const py::handle& v) {
  double x = 0.0;
  try {
    x = py::float_(py::reinterpret_borrow<py::object>(v)).cast<double>();
  } catch (const py::error_already_set&) {
    throw py::value_error(std::string("option ") + f.name + ": expected a number, got " +
                          std::string(py::str(py::type::of(v).attr("__name__"))));
  }
  try {
    pose::set_option(f, o, x);
  } catch (const std::invalid_argument& e) {
    throw py::value_error(e.what());
  }
}

const pose::OptionField& field_named(const std::string& name) {
  const pose::OptionField* f = pose::find_option(name);
  if (!f) throw py::value_error("unknown option '" + name + "' (PoseOptions.fields() lists them)");
  return *f;
}

py::object field_value(const pose::OptionField& f, pose::PoseOptions& o) {
  return std::visit([](auto* p) { return py::cast(*p); }, f.member(o));
}

// PoseOptions from None (defaults), a PoseOptions or a dict of overrides; checked whole.
pose::PoseOptions options_from(const py::object& options) {
  pose::PoseOptions o;
  if (options.is_none()) return o;
  if (py::isinstance<pose::PoseOptions>(options)) {
    o = options.cast<pose::PoseOptions>();
  } else if (py::isinstance<py::dict>(options)) {
    for (const auto& [k, v] : options.cast<py::dict>()) set_field(field_named(py::str(k)), o, v);
  } else {
    throw py::type_error("options: expected a PoseOptions, a dict or None");
  }
  try {
    pose::validate(o);
  } catch (const std::invalid_argument& e) {
    throw py::value_error(e.what());
  }
  return o;
}

// Every estimator setting, as text: the estimator cache's key.
std::string estimator_key(pose::PoseOptions o) {
  std::ostringstream s;
  s.precision(17);
  for (const pose::OptionField& f : pose::option_fields()) s << pose::option_value(f, o) << ";";
  return s.str();
}

// One estimator per (model object, options), rebuilt if the model's rays change.
std::shared_ptr<const PoseEstimator> estimator_for(const PatternModel& m,
                                                   const pose::PoseOptions& opt = {}) {
  static std::mutex mu;
  static std::unordered_map<std::string, std::pair<double, std::shared_ptr<PoseEstimator>>> cache;
  const std::string key =
      std::to_string(reinterpret_cast<std::uintptr_t>(&m)) + ":" + estimator_key(opt);
  const double fp = m.rays().sum() + 1e3 * static_cast<double>(m.size());
  std::lock_guard<std::mutex> lock(mu);
  auto it = cache.find(key);
  if (it != cache.end() && it->second.first == fp) return it->second.second;
  if (cache.size() > 32) cache.clear();
  auto e = std::make_shared<PoseEstimator>(m, opt.estimator);
  cache[key] = {fp, e};
  return e;
}

// Stop request for a call running without the GIL: true once Python has a pending
// signal whose handler raised (Ctrl-C: KeyboardInterrupt), the error left set.
bool python_signal_pending() {
  py::gil_scoped_acquire gil;
  return PyErr_CheckSignals() != 0;
}

Eigen::Vector3d vec(const Eigen::Vector3d& v) { return v; }

// patterntrack.PoseOptions: one attribute per field of the table, checked when set.
void bind_pose_options(py::module_& m) {
  py::class_<pose::PoseOptions> cls(
      m, "PoseOptions",
      "Every setting of the pose estimator and the tracker (pose_options.h). PoseOptions(**kw) "
      "overrides defaults; every attribute is checked when set (ValueError naming the field, "
      "its limits and unit). PoseOptions.fields() lists name, default, limits, unit and help.");
  cls.def(py::init([](const py::kwargs& kw) {
            pose::PoseOptions o;
            for (const auto& [k, v] : kw) set_field(field_named(py::str(k)), o, v);
            try {
              pose::validate(o);
            } catch (const std::invalid_argument& e) {
              throw py::value_error(e.what());
            }
            return o;
          }),
          "PoseOptions(**fields): defaults with the given fields overridden.");
  for (const pose::OptionField& f : pose::option_fields()) {
    const std::string doc = std::string(f.help) + (*f.unit ? std::string(" (") + f.unit + ")" : "");
    const pose::OptionField* fp = &f;
    cls.def_property(
        f.name, [fp](pose::PoseOptions& o) { return field_value(*fp, o); },
        [fp](pose::PoseOptions& o, const py::object& v) { set_field(*fp, o, v); }, doc.c_str());
  }
  cls.def_static(
      "fields",
      []() {
        py::list out;
        pose::PoseOptions o;
        for (const pose::OptionField& f : pose::option_fields()) {
          py::dict d;
          d["name"] = f.name;
          d["default"] = field_value(f, o);
          d["min"] = f.lo;
          d["max"] = f.hi;
          d["min_excluded"] = f.lo_open;
          d["unit"] = f.unit;
          d["help"] = f.help;
          out.append(d);
        }
        return out;
      },
      "List of dicts: name, default, min, max, min_excluded, unit, help of every field.");
  cls.def("to_dict", [](pose::PoseOptions& o) {
    py::dict d;
    for (const pose::OptionField& f : pose::option_fields()) d[f.name] = field_value(f, o);
    return d;
  });
  cls.def("__repr__", [](pose::PoseOptions& o) {
    pose::PoseOptions def;
    std::ostringstream s;
    s << "PoseOptions(";
    bool first = true;
    for (const pose::OptionField& f : pose::option_fields())
      if (pose::option_value(f, o) != pose::option_value(f, def)) {
        s << (first ? "" : ", ") << f.name << "=" << pose::option_value(f, o);
        first = false;
      }
    s << ")";
    return s.str();
  });
}

}  // namespace

void bind_pose(py::module_& m) {
  py::class_<PoseEstimate>(m, "PoseEstimate",
                           "A peer projector pose: x_viewer = R @ x_projector + t (metres). "
                           "When ok is False, reason says why.")
      .def_readonly("ok", &PoseEstimate::ok)
      .def_readonly("reason", &PoseEstimate::reason)
      .def_property_readonly(
          "R", [](const PoseEstimate& e) -> Eigen::Matrix3d { return e.T_viewer_projector.R; },
          "(3, 3) rotation, projector frame -> viewer IR camera frame.")
      .def_property_readonly(
          "t", [](const PoseEstimate& e) { return vec(e.T_viewer_projector.t); },
          "(3,) projector centre in the viewer IR camera frame, metres.")
      .def_readonly("inliers", &PoseEstimate::inliers, "dots matched to model dots")
      .def_readonly("rms", &PoseEstimate::rms, "inlier ray-angle RMS, radians")
      .def_readonly("cost", &PoseEstimate::cost,
                    "refined cost, mean whitened sigma^2 over all dots (lower is better)")
      .def_readonly("ambiguity", &PoseEstimate::ambiguity,
                    "How well the runner-up (most often the near-180-degree roll twin or a lattice "
                    "shift) explains the frame, 0..1: exp(-D / ambiguity_scale) with D its excess "
                    "whitened cost summed over the dots (sigma^2); 1 a tie, 0 no runner-up. An "
                    "estimate with ambiguity >= max_ambiguity (default 0.5) is not ok and has "
                    "ambiguous = True. Calibrated for a model of one phase on the independent "
                    "bench (docs/robustness.md): of ok estimates (ambiguity < 0.5), 1.4 % wrong "
                    "(off by more than 10 cm or 5 deg) on the tuning seeds and 1.48 % on the "
                    "reporting seed; the target of 0.5 % is not met yet. A model of several "
                    "phases reports it without refusing (lattice_max_ambiguity).")
      .def_readonly("ambiguous", &PoseEstimate::ambiguous,
                    "True when the pose passed every test but ambiguity: ok is False, the "
                    "pose (and runner_up_R/t) is the best guess; a Tracker resolves it "
                    "over frames.")
      .def_readonly("inlier_cost", &PoseEstimate::inlier_cost,
                    "mean whitened cost per matched dot, sigma^2 (about 2 for a right pose; "
                    "above max_inlier_cost the pose is not ok)")
      .def_property_readonly(
          "matches",
          [](const PoseEstimate& e) {
            py::array_t<int> a(static_cast<py::ssize_t>(e.matches.size()));
            std::copy(e.matches.begin(), e.matches.end(), a.mutable_data());
            return a;
          },
          "(N,) int: model dot id of each input point, -1 if unmatched.")
      .def_readonly("has_runner_up", &PoseEstimate::has_runner_up)
      .def_property_readonly(
          "runner_up_R",
          [](const PoseEstimate& e) -> Eigen::Matrix3d { return e.runner_up_T_viewer_projector.R; })
      .def_property_readonly(
          "runner_up_t",
          [](const PoseEstimate& e) { return vec(e.runner_up_T_viewer_projector.t); })
      .def_readonly("runner_up_cost", &PoseEstimate::runner_up_cost)
      .def_readonly("runner_up_inliers", &PoseEstimate::runner_up_inliers)
      .def_readonly("source", &PoseEstimate::source,
                    "'search' (full search), 'track' (from the tracker's prior) or 'runner-up'")
      .def_property_readonly(
          "raw_R",
          [](const PoseEstimate& e) -> Eigen::Matrix3d { return e.raw_T_viewer_projector.R; },
          "Tracker: unsmoothed measurement rotation.")
      .def_property_readonly(
          "raw_t", [](const PoseEstimate& e) { return vec(e.raw_T_viewer_projector.t); },
          "Tracker: unsmoothed measurement position, metres.")
      .def_readonly("matched_phases", &PoseEstimate::matched_phases,
                    "Emission phase indices of the matched dots, sorted.")
      .def_readonly("phase_shifts", &PoseEstimate::phase_shifts,
                    "Row shifts of the labels that explain the frame as well (0, this "
                    "estimate, first); one entry: the absolute phase is known.")
      .def_readonly("possible_phases", &PoseEstimate::possible_phases,
                    "For each of phase_shifts, the phases the frame then shows.")
      .def_property_readonly(
          "phase_resolved", [](const PoseEstimate& e) { return e.possible_phases.size() == 1; },
          "True when one absolute labelling of the phases explains the frame (or the track).")
      .def_readonly("squares_tried", &PoseEstimate::squares_tried)
      .def_readonly("hypotheses", &PoseEstimate::hypotheses)
      .def_readonly("time_s", &PoseEstimate::time_s, "solver wall time, seconds")
      .def_readonly("cpu_time_s", &PoseEstimate::cpu_time_s,
                    "solver CPU time on the calling thread, seconds")
      .def("__bool__", [](const PoseEstimate& e) { return e.ok; })
      .def("__repr__", [](const PoseEstimate& e) {
        std::ostringstream s;
        if (!e.ok) {
          s << "<PoseEstimate ok=False reason='" << e.reason << "'>";
        } else {
          const Eigen::Vector3d t = e.T_viewer_projector.t;
          s << "<PoseEstimate ok=True t=[" << t.x() << ", " << t.y() << ", " << t.z()
            << "] inliers=" << e.inliers << " rms=" << e.rms << " ambiguity=" << e.ambiguity
            << " source=" << e.source << ">";
        }
        return s.str();
      });

  bind_pose_options(m);

  m.def(
      "estimate_pose",
      [](const py::object& points, const PatternModel& model, const py::object& options,
         const py::object& prior) {
        const Eigen::Matrix3Xd P = to_points(points);
        const auto est = estimator_for(model, options_from(options));
        if (prior.is_none()) {
          PoseEstimate e;
          {
            py::gil_scoped_release release;
            e = est->estimate(P, true, python_signal_pending);
          }
          if (e.cancelled) throw py::error_already_set();
          return e;
        }
        const auto Rt = prior.cast<std::pair<Eigen::Matrix3d, Eigen::Vector3d>>();
        const Rigid T{Rt.first, Rt.second};
        if (!T.R.allFinite() || !T.t.allFinite() ||
            (T.R.transpose() * T.R - Eigen::Matrix3d::Identity()).norm() > 1e-6 ||
            T.R.determinant() < 0.0)
          throw py::value_error("prior: need (R, t) with R a rotation and t finite");
        py::gil_scoped_release release;
        return est->refine_from(P, T, 0.4);
      },
      py::arg("points"), py::arg("model"), py::arg("options") = py::none(),
      py::arg("prior") = py::none(),
      "Pose of the peer's projector from one frame of its dots.\n\n"
      "points: (N, 3) float64, metres, viewer IR camera frame. model: the peer's PatternModel.\n"
      "options: a PoseOptions, a dict of PoseOptions fields (e.g. {'depth_sigma_rel': 0.005}) or\n"
      "None for the defaults.\n"
      "prior: optional (R, t) T_viewer_projector: no search, match and refine from it.\n"
      "Returns a PoseEstimate (ok=False with a reason on a hard frame, and on more than\n"
      "options.max_points points, default 4096: 'too many points: ...'; decimate first).\n"
      "Raises ValueError on malformed input (wrong shape, empty, NaN or inf) or an unknown or\n"
      "out-of-range option. Interruptible: Ctrl-C during the search raises KeyboardInterrupt\n"
      "(the search polls for signals every 10 ms; the GIL is released while it runs).");

  m.def(
      "refine_pose_with_matches",
      [](const py::object& points, const PatternModel& model, const std::vector<int>& matches,
         const Eigen::Matrix3d& R, const Eigen::Vector3d& t, int iterations) {
        const Eigen::Matrix3Xd P = to_points(points);
        if (matches.size() != static_cast<std::size_t>(P.cols()))
          throw py::value_error("matches: need one model dot id (or -1) per point");
        for (int id : matches)
          if (id < -1 || id >= static_cast<int>(model.size()))
            throw py::value_error("matches: model dot id out of range");
        const auto est = estimator_for(model);
        py::gil_scoped_release release;
        pose::RefineOptions lsq = est->options().refine;
        lsq.huber = 1e9;  // plain (noise-weighted) least squares
        const Rigid T =
            pose::lm_refine(est->index(), P, matches, Rigid{R, t}.inverse(), iterations, lsq)
                .inverse();
        return std::make_pair(Eigen::Matrix3d(T.R), vec(T.t));
      },
      py::arg("points"), py::arg("model"), py::arg("matches"), py::arg("R"), py::arg("t"),
      py::arg("iterations") = 20,
      "Noise-weighted least squares on ray angles with the given correspondences (no robust "
      "loss), from "
      "the pose (R, t) = T_viewer_projector; returns the refined (R, t). For evaluation.");

  py::class_<Tracker>(m, "Tracker",
                      "Temporal filter over estimate_pose: prior from the last pose with "
                      "constant velocity, motion gate, re-acquisition, alpha-beta smoothing.")
      .def(py::init([](const PatternModel& model, const py::object& options,
                       const py::object& max_speed, const py::object& lost_after,
                       const py::object& alpha, const py::object& beta) {
             pose::PoseOptions o = options_from(options);
             const std::pair<const char*, const py::object*> legacy[] = {
                 {"max_speed", &max_speed},
                 {"lost_after", &lost_after},
                 {"alpha", &alpha},
                 {"beta", &beta}};
             for (const auto& [name, v] : legacy)
               if (!v->is_none()) set_field(field_named(name), o, *v);
             return std::make_unique<Tracker>(model, o.tracker, o.estimator);
           }),
           py::arg("model"), py::arg("options") = py::none(), py::arg("max_speed") = py::none(),
           py::arg("lost_after") = py::none(), py::arg("alpha") = py::none(),
           py::arg("beta") = py::none(),
           "options: a PoseOptions or a dict of its fields (estimator and tracker settings), or "
           "None. max_speed (m/s motion gate), lost_after (s without a pose before "
           "re-acquiring), alpha, beta (smoothing gains): shorthands for those fields. "
           "ValueError names a field outside its limits.")
      .def(
          "update",
          [](Tracker& trk, const py::object& points, double timestamp, const py::object& timing) {
            const Eigen::Matrix3Xd P = to_points(points);
            if (!std::isfinite(timestamp)) throw py::value_error("timestamp is not finite");
            pose::FrameTiming ft;
            if (!timing.is_none()) {
              std::pair<long long, long long> label;
              try {
                label = timing.cast<std::pair<long long, long long>>();
              } catch (const py::cast_error&) {
                throw py::value_error(
                    "timing: expected (emitter_track, emission_index), two ints >= 0");
              }
              if (label.first < 0 || label.second < 0 || label.first > INT32_MAX)
                throw py::value_error("timing: emitter_track and emission_index must be >= 0");
              ft.emitter_track = static_cast<int>(label.first);
              ft.emission_index = label.second;
            }
            py::gil_scoped_release release;
            return trk.update(P, timestamp, ft);
          },
          py::arg("points"), py::arg("timestamp"), py::arg("timing") = py::none(),
          "Feed one frame: points (N, 3) metres, viewer frame; timestamp in seconds; timing: "
          "optional (emitter_track, emission_index) label of the frame from the module. "
          "Returns a PoseEstimate with the smoothed pose (raw_R, raw_t: the measurement).")
      .def("reset", &Tracker::reset)
      .def_property_readonly("tracking", &Tracker::tracking)
      .def_property_readonly("phase_shifts", &Tracker::phase_shifts,
                             "Row shifts of the track's labels still possible (0: as tracked).")
      .def_property_readonly("phase_resolved", &Tracker::phase_resolved,
                             "True once the track's absolute phase is known.");

  py::class_<pose::DeviceModel>(m, "DeviceModel",
                                "Where a peer device's projector sits on the device "
                                "(patterns/devices.json).")
      .def_static(
          "from_file",
          [](const std::string& path, const std::string& name) {
            try {
              return pose::DeviceModel::from_file(path, name);
            } catch (const std::invalid_argument& e) {
              throw py::value_error(e.what());
            }
          },
          py::arg("path"), py::arg("name"))
      .def_static(
          "names",
          [](const std::string& path) {
            try {
              return pose::DeviceModel::names(path);
            } catch (const std::invalid_argument& e) {
              throw py::value_error(e.what());
            }
          },
          py::arg("path"))
      .def_property_readonly("name", &pose::DeviceModel::name)
      .def_property_readonly("pattern", &pose::DeviceModel::pattern)
      .def_property_readonly(
          "R",
          [](const pose::DeviceModel& d) -> Eigen::Matrix3d { return d.T_device_projector().R; },
          "T_device_projector rotation.")
      .def_property_readonly(
          "t", [](const pose::DeviceModel& d) { return vec(d.T_device_projector().t); },
          "T_device_projector translation, metres.")
      .def(
          "device_pose",
          [](const pose::DeviceModel& d, const PoseEstimate& e) {
            const Rigid T = d.device_pose(e.T_viewer_projector);
            return py::make_tuple(Eigen::Matrix3d(T.R), vec(T.t));
          },
          py::arg("estimate"),
          "(R, t) of the peer device in the viewer frame: T_viewer_projector composed with "
          "inverse(T_device_projector).")
      .def("__repr__", [](const pose::DeviceModel& d) {
        return "<DeviceModel " + d.name() + " pattern " + d.pattern() + ">";
      });
}

}  // namespace pt::python
