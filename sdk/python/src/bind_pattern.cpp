#include <pybind11/eigen.h>
#include <pybind11/stl.h>

#include <map>

#include "bindings.h"
#include "patterntrack/pattern_model.h"

namespace py = pybind11;

namespace pt::python {

void bind_pattern(py::module_& m) {
  py::register_exception<PatternModelError>(m, "PatternModelError", PyExc_ValueError);

  py::class_<PatternModel>(m, "PatternModel",
                           "A peer emitter's dot pattern: one selection (an emission phase, or "
                           "'all' for the whole lattice) of a JSON model file, validated on load.")
      .def_static("from_file", &PatternModel::from_file, py::arg("path"), py::arg("phase") = "",
                  "Load and validate a pattern model file and select `phase` (empty: the "
                  "file's default phase; 'all': the whole lattice in lattice order); raises "
                  "PatternModelError (a ValueError) naming the file and the problem.")
      .def("select", &PatternModel::select, py::arg("phase"),
           "The same file's model with another selection (a phase name or 'all').")
      .def_property_readonly("name", &PatternModel::name)
      .def_property_readonly("phase", &PatternModel::phase_name)
      .def_property_readonly("format", &PatternModel::format)
      .def_property_readonly("default_phase", &PatternModel::default_phase)
      .def_property_readonly(
          "phases",
          [](const PatternModel& p) {
            std::vector<std::string> names;
            for (const PatternPhase& ph : p.phases()) names.push_back(ph.name);
            return names;
          },
          "Names of the file's selections, in file order.")
      .def_property_readonly(
          "phase_names",
          [](const PatternModel& p) {
            std::map<int, std::string> names;
            for (const PatternPhase& ph : p.phases())
              if (ph.index >= 0) names[ph.index] = ph.name;
            return names;
          },
          "{emission phase index: selection name} of the single-phase selections.")
      .def_property_readonly(
          "phase_index",
          [](const PatternModel& p) {
            Eigen::VectorXi out(p.size());
            for (std::size_t i = 0; i < p.size(); ++i) out[i] = p.dots()[i].phase;
            return out;
          },
          "(N,) int: emission phase index of each dot (row % 4 for the iPhone), -1 when "
          "the file does not give phases (format 1).")
      .def_property_readonly("phase_indices", &PatternModel::phase_indices,
                             "Emission phase indices the selected dots belong to, sorted.")
      .def_property_readonly("lattice_phase_indices", &PatternModel::lattice_phase_indices,
                             "Emission phase indices the lattice has, sorted (empty: format 1).")
      .def_property_readonly(
          "rays", [](const PatternModel& p) -> Eigen::MatrixX3d { return p.rays().transpose(); },
          "(N, 3) float64 unit rays in the emitter frame (x right, y down, z forward).")
      .def_property_readonly(
          "plane",
          [](const PatternModel& p) {
            Eigen::MatrixX2d out(p.size(), 2);
            for (std::size_t i = 0; i < p.size(); ++i) out.row(i) = p.dots()[i].plane.transpose();
            return out;
          },
          "(N, 2) dot positions on the emitter image plane, pitch units.")
      .def_property_readonly(
          "grid_index",
          [](const PatternModel& p) {
            Eigen::Matrix<int, Eigen::Dynamic, 5, Eigen::RowMajor> out(p.size(), 5);
            for (std::size_t i = 0; i < p.size(); ++i) {
              const PatternDot& d = p.dots()[i];
              out.row(i) << d.lattice_id, d.minigrid_x, d.minigrid_y, d.row, d.col;
            }
            return out;
          },
          "(N, 5) int: lattice id, minigrid x, minigrid y, row, column of each dot.")
      .def_property_readonly(
          "squares",
          [](const PatternModel& p) {
            Eigen::Matrix<int, Eigen::Dynamic, 4, Eigen::RowMajor> out(p.squares().size(), 4);
            for (std::size_t i = 0; i < p.squares().size(); ++i)
              for (int k = 0; k < 4; ++k) out(i, k) = p.squares()[i][k];
            return out;
          },
          "(S, 4) int: unit squares, corners TL, TR, BR, BL as seen from the emitter.")
      .def_property_readonly("lattice_size",
                             [](const PatternModel& p) { return p.lattice().size(); })
      .def("__len__", &PatternModel::size)
      .def("__repr__", [](const PatternModel& p) {
        return "<PatternModel " + p.name() + " phase " + p.phase_name() + ", " +
               std::to_string(p.size()) + " dots, " + std::to_string(p.squares().size()) +
               " squares>";
      });
}

}  // namespace pt::python
