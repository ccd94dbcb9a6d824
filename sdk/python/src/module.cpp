#include "bindings.h"

PYBIND11_MODULE(_core, m) {
  m.doc() = "PatternTrack SDK core (C++). Use the patterntrack package, not this module.";
  pt::python::bind_pattern(m);
  pt::python::bind_camera(m);
  pt::python::bind_pose(m);
  pt::python::bind_wire(m);
}
