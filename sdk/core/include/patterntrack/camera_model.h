// CameraModel: calibrated intrinsics of the module's IR camera.
//
// Two models, defined exactly as OpenCV defines them so that the C++ firmware
// and the Python tools (cv2) agree to numerical precision:
//   pinhole  radial + tangential, 0..5 coefficients in OpenCV order
//            [k1, k2, p1, p2, k3], missing trailing ones are 0 (cv::projectPoints).
//   fisheye  equidistant, 0..4 coefficients [k1, k2, k3, k4]
//            (cv::fisheye::projectPoints):
//            theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8).
// Valid field (as sdk/python/patterntrack/camera.py): a point projects only if
// Z > 0 and its radius (pinhole r = |(X, Y)| / Z, fisheye theta = atan r) is
// below max_radius(), where the radial mapping stops increasing (capped at
// r = 10 and theta = pi/2); past it the polynomial folds back into the image.
//
// Frames and units: camera frame x right, y down, z forward, metres (any unit
// works for projection: only directions matter). Pixel coordinates have pixel
// centres at integers: (0, 0) is the centre of the top-left pixel, as in OpenCV.
// "Normalised" coordinates are (X/Z, Y/Z) of the undistorted pinhole image.
//
// camera.json (the capture folder's intrinsics, docs/design.md) is defined here
// and only here; patterntrack/camera.py reads it through this parser (binding
// patterntrack._core.parse_camera_json), and tests/vectors/camera/ pins the
// verdicts of both:
//   {"width", "height": integers in 1..65535, "fx", "fy": numbers > 0,
//    "cx", "cy": numbers, "model": "pinhole" | "fisheye",
//    "dist": array of at most 5 (pinhole) or 4 (fisheye) numbers}
// All keys are required, other keys are ignored, numbers must be finite (JSON
// has no NaN or infinity). Any problem throws CameraModelError naming the
// origin, the key and what it must be.
#pragma once

#include <Eigen/Core>
#include <stdexcept>
#include <string>
#include <vector>

namespace pt {

class CameraModelError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

enum class LensModel { kPinhole, kFisheye };

// The keys camera.json must have, and the largest image side it may state.
inline constexpr const char* kCameraJsonKeys[] = {"width", "height", "fx",    "fy",
                                                  "cx",    "cy",     "model", "dist"};
inline constexpr int kMaxImageSide = 65535;

class CameraModel {
 public:
  CameraModel() = default;
  // Validates and builds a model; throws CameraModelError on bad values.
  CameraModel(int width, int height, double fx, double fy, double cx, double cy, LensModel model,
              std::vector<double> dist);

  static CameraModel from_file(const std::string& path);
  // Parses camera.json text; `origin` names the source in error messages.
  static CameraModel from_json_text(const std::string& text, const std::string& origin);
  // camera.json text for this model.
  std::string to_json_text() const;

  int width() const { return width_; }
  int height() const { return height_; }
  double fx() const { return fx_; }
  double fy() const { return fy_; }
  double cx() const { return cx_; }
  double cy() const { return cy_; }
  LensModel model() const { return model_; }
  const std::vector<double>& dist() const { return dist_; }
  // Largest pinhole r (fisheye: theta, radians) that projects; see above.
  double max_radius() const { return max_radius_; }

  // Normalised undistorted (x, y) -> normalised distorted (x', y') for the
  // pinhole model; for the fisheye model the input is (X/Z, Y/Z) as well.
  Eigen::Vector2d distort_normalised(const Eigen::Vector2d& xy) const;

  // 3D point in the camera frame -> pixel. False when the point is not in
  // front of the camera (Z <= 0) or not finite.
  bool project(const Eigen::Vector3d& p_cam, Eigen::Vector2d* pixel) const;

  // Pixel -> normalised undistorted (X/Z, Y/Z), solved to 1e-12 (not
  // OpenCV's default of five fixed-point iterations). False when the solver
  // does not converge or the answer does not reproject within 1e-3 px
  // (pixel outside the model's valid field).
  bool undistort(const Eigen::Vector2d& pixel, Eigen::Vector2d* xy) const;

  // Pixel -> unit ray in the camera frame. False as for undistort().
  bool pixel_ray(const Eigen::Vector2d& pixel, Eigen::Vector3d* ray) const;

 private:
  // Pinhole distortion with its 2x2 Jacobian d(distorted)/d(xy).
  Eigen::Vector2d distort_pinhole(const Eigen::Vector2d& xy, Eigen::Matrix2d* jac) const;
  double compute_max_radius() const;
  bool undistort_pinhole(const Eigen::Vector2d& xd, Eigen::Vector2d* xy) const;
  bool undistort_fisheye(const Eigen::Vector2d& xd, Eigen::Vector2d* xy) const;

  int width_ = 0;
  int height_ = 0;
  double fx_ = 1, fy_ = 1, cx_ = 0, cy_ = 0;
  LensModel model_ = LensModel::kPinhole;
  std::vector<double> dist_;
  double k_[5] = {0, 0, 0, 0, 0};  // dist_ padded with zeros
  double max_radius_ = 10.0;
};

}  // namespace pt
