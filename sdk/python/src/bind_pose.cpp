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

#include "bindings.h"
#include "patterntrack/pattern_model.h"
#include "patterntrack/pose/device_model.h"
#include "patterntrack/pose/pose_estimator.h"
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

// Estimator options from a dict of overrides (None: defaults); ValueError on unknown keys.
pose::EstimatorOptions estimator_options(const py::object& options, std::string& key) {
  pose::EstimatorOptions o;
  if (options.is_none()) return o;
  const py::dict d = options.cast<py::dict>();
  for (const auto& [k, v] : d) {
    const std::string name = py::str(k);
    const double x = v.cast<double>();
    key += name + "=" + std::to_string(x) + ";";
    auto noise = [&](auto member) {
      o.refine.*member = x;
      o.quick.*member = x;
    };
    // "fast_min_squares", "thorough_quick_refine", ...: a field of one search pass.
    auto effort = [&](const char* prefix, pose::SearchEffort& e) {
      const std::string p(prefix);
      if (name.compare(0, p.size(), p) != 0) return false;
      const std::string f = name.substr(p.size());
      int* field = f == "min_squares"        ? &e.min_squares
                   : f == "max_squares"      ? &e.max_squares
                   : f == "classes_expanded" ? &e.classes_expanded
                   : f == "quick_refine"     ? &e.quick_refine
                   : f == "full_refine"      ? &e.full_refine
                                             : nullptr;
      if (!field) return false;
      *field = static_cast<int>(x);
      return true;
    };
    if (name == "min_points")
      o.min_points = static_cast<int>(x);
    else if (name == "min_inliers")
      o.min_inliers = static_cast<int>(x);
    else if (name == "min_inlier_fraction")
      o.min_inlier_fraction = x;
    else if (name == "max_rms")
      o.max_rms = x;
    else if (name == "coarse_tolerance")
      o.coarse_tolerance = x;
    else if (name == "good_fraction")
      o.good_fraction = x;
    else if (name == "settled_cost")
      o.settled_cost = x;
    else if (name == "use_symmetry")
      o.use_symmetry = x != 0.0;
    else if (effort("fast_", o.fast) || effort("thorough_", o.thorough))
      continue;
    else if (name == "relabel_radius")
      o.relabel_radius = static_cast<int>(x);
    else if (name == "relabel_refine")
      o.relabel_refine = static_cast<int>(x);
    else if (name == "relabel_margin")
      o.relabel_margin = x;
    else if (name == "refine_rounds")
      o.refine.rounds = static_cast<int>(x);
    else if (name == "refine_iterations")
      o.refine.iterations = static_cast<int>(x);
    else if (name == "quick_rounds")
      o.quick.rounds = static_cast<int>(x);
    else if (name == "quick_iterations")
      o.quick.iterations = static_cast<int>(x);
    else if (name == "pixel_sigma_rad")
      noise(&pose::RefineOptions::pixel_sigma_rad);
    else if (name == "depth_sigma_const")
      noise(&pose::RefineOptions::depth_sigma_const);
    else if (name == "depth_sigma_rel")
      noise(&pose::RefineOptions::depth_sigma_rel);
    else
      throw py::value_error("estimate_pose: unknown option '" + name + "'");
  }
  return o;
}

// One estimator per (model object, options), rebuilt if the model's rays change.
std::shared_ptr<const PoseEstimator> estimator_for(const PatternModel& m,
                                                   const py::object& options = py::none()) {
  static std::mutex mu;
  static std::unordered_map<std::string, std::pair<double, std::shared_ptr<PoseEstimator>>> cache;
  std::string key = std::to_string(reinterpret_cast<std::uintptr_t>(&m)) + ":";
  const pose::EstimatorOptions opt = estimator_options(options, key);
  const double fp = m.rays().sum() + 1e3 * static_cast<double>(m.size());
  std::lock_guard<std::mutex> lock(mu);
  auto it = cache.find(key);
  if (it != cache.end() && it->second.first == fp) return it->second.second;
  if (cache.size() > 32) cache.clear();
  auto e = std::make_shared<PoseEstimator>(m, opt);
  cache[key] = {fp, e};
  return e;
}

Eigen::Vector3d vec(const Eigen::Vector3d& v) { return v; }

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
                    "refined cost over all dots, pitch^2 (lower is better)")
      .def_readonly("ambiguity", &PoseEstimate::ambiguity,
                    "runner-up score / best score (score = 1 / cost), 0..1; near 1: ambiguous")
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

  m.def(
      "estimate_pose",
      [](const py::object& points, const PatternModel& model, const py::object& options,
         const py::object& prior) {
        const Eigen::Matrix3Xd P = to_points(points);
        const auto est = estimator_for(model, options);
        if (prior.is_none()) {
          py::gil_scoped_release release;
          return est->estimate(P);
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
      "options: optional dict of estimator settings (see pose_estimator.h), e.g.\n"
      "{'depth_sigma_const': 0.003, 'depth_sigma_rel': 0.004, 'thorough_max_squares': 32}.\n"
      "prior: optional (R, t) T_viewer_projector: no search, match and refine from it.\n"
      "Returns a PoseEstimate (ok=False with a reason on a hard frame). Raises ValueError on\n"
      "malformed input (wrong shape, empty, NaN or inf) or an unknown option.");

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
      .def(py::init([](const PatternModel& model, double max_speed, double lost_after, double alpha,
                       double beta) {
             if (!(max_speed > 0.0) || !(lost_after > 0.0) || !(alpha > 0.0 && alpha <= 1.0) ||
                 !(beta >= 0.0 && beta <= 1.0))
               throw py::value_error(
                   "Tracker: need max_speed > 0, lost_after > 0, 0 < alpha <= 1, 0 <= beta <= 1");
             pose::TrackerOptions o;
             o.max_speed = max_speed;
             o.lost_after = lost_after;
             o.alpha = alpha;
             o.beta = beta;
             return std::make_unique<Tracker>(model, o);
           }),
           py::arg("model"), py::arg("max_speed") = pose::TrackerOptions{}.max_speed,
           py::arg("lost_after") = pose::TrackerOptions{}.lost_after,
           py::arg("alpha") = pose::TrackerOptions{}.alpha,
           py::arg("beta") = pose::TrackerOptions{}.beta,
           "max_speed: m/s motion gate (default 20 cm per 33 ms); lost_after: seconds without a "
           "pose before re-acquiring; alpha, beta: smoothing gains.")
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
