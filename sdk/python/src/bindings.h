// One registration function per bound concept; module.cpp calls them in order.
#pragma once

#include <pybind11/pybind11.h>

namespace pt::python {

void bind_pattern(pybind11::module_& m);  // PatternModel
void bind_camera(pybind11::module_& m);   // camera.json parser (CameraModel)
void bind_pose(pybind11::module_& m);     // estimate_pose, PoseEstimate, Tracker
void bind_wire(pybind11::module_& m);     // wire codec, framing, time sync, auth

}  // namespace pt::python
