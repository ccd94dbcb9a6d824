#include <pybind11/stl.h>

#include "bindings.h"
#include "patterntrack/camera_model.h"

namespace py = pybind11;

namespace pt::python {

void bind_camera(py::module_& m) {
  py::register_exception<CameraModelError>(m, "CameraModelError", PyExc_ValueError);

  m.def(
      "parse_camera_json",
      [](const std::string& text, const std::string& origin) {
        const CameraModel c = CameraModel::from_json_text(text, origin);
        py::dict out;
        out["width"] = c.width();
        out["height"] = c.height();
        out["fx"] = c.fx();
        out["fy"] = c.fy();
        out["cx"] = c.cx();
        out["cy"] = c.cy();
        out["model"] = c.model() == LensModel::kPinhole ? "pinhole" : "fisheye";
        out["dist"] = c.dist();
        out["max_radius"] = c.max_radius();
        return out;
      },
      py::arg("text"), py::arg("origin"),
      "Parse and validate camera.json text with the SDK's one definition of the format "
      "(sdk/core camera_model.h). Returns its fields and max_radius (the largest pinhole r "
      "or fisheye theta that projects); raises CameraModelError (a ValueError) naming "
      "`origin`, the key and the problem.");
}

}  // namespace pt::python
