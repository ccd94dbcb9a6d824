#include "patterntrack/camera_model.h"

#include <Eigen/Dense>
#include <cmath>
#include <complex>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

namespace pt {
namespace {

using nlohmann::json;

constexpr int kMaxIterations = 50;
constexpr double kSolveTolerance = 1e-12;  // normalised units
constexpr double kMaxFisheyeTheta = M_PI / 2;
constexpr double kUnprojectTolerancePx = 1e-3;
constexpr double kMaxPinholeRadius = 10.0;

double finite_positive(double v, const char* name) {
  if (!std::isfinite(v) || v <= 0) {
    throw CameraModelError(std::string("focal lengths must be positive finite numbers, got '") +
                           name + "' = " + std::to_string(v));
  }
  return v;
}

}  // namespace

CameraModel::CameraModel(int width, int height, double fx, double fy, double cx, double cy,
                         LensModel model, std::vector<double> dist)
    : width_(width),
      height_(height),
      fx_(fx),
      fy_(fy),
      cx_(cx),
      cy_(cy),
      model_(model),
      dist_(std::move(dist)) {
  if (width <= 0 || height <= 0 || width > kMaxImageSide || height > kMaxImageSide) {
    throw CameraModelError("'width' and 'height' must be in 1.." + std::to_string(kMaxImageSide) +
                           ", got " + std::to_string(width) + "x" + std::to_string(height));
  }
  finite_positive(fx, "fx");
  finite_positive(fy, "fy");
  if (!std::isfinite(cx) || !std::isfinite(cy)) {
    throw CameraModelError("'cx' and 'cy' must be finite numbers");
  }
  for (double k : dist_) {
    if (!std::isfinite(k)) throw CameraModelError("'dist' entries must be finite numbers");
  }
  const std::size_t max_n = model == LensModel::kPinhole ? 5 : 4;
  if (dist_.size() > max_n) {
    throw CameraModelError(std::string("'dist' for model \"") +
                           (model == LensModel::kPinhole ? "pinhole" : "fisheye") +
                           "\" takes at most " + std::to_string(max_n) + " coefficients, got " +
                           std::to_string(dist_.size()));
  }
  for (std::size_t i = 0; i < dist_.size(); ++i) k_[i] = dist_[i];
  max_radius_ = compute_max_radius();
}

CameraModel CameraModel::from_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw CameraModelError("camera file " + path + ": cannot open");
  std::stringstream ss;
  ss << in.rdbuf();
  return from_json_text(ss.str(), "camera file " + path);
}

CameraModel CameraModel::from_json_text(const std::string& text, const std::string& origin) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {
    throw CameraModelError(origin + ": not valid JSON (" + e.what() + ")");
  }
  auto bad = [&](const std::string& what) { return CameraModelError(origin + ": " + what); };
  if (!j.is_object()) {
    throw bad(std::string("expected a JSON object, got ") + j.type_name());
  }
  std::string missing;
  for (const char* key : kCameraJsonKeys) {
    if (!j.contains(key)) missing += (missing.empty() ? "" : ", ") + std::string(key);
  }
  if (!missing.empty()) throw bad("missing key(s) " + missing);
  // Booleans are not numbers here (nlohmann keeps them apart as JSON does).
  auto got = [&](const char* key) { return ", got " + j.at(key).dump(); };
  auto size = [&](const char* key) {
    const json& v = j.at(key);
    if (!v.is_number_integer() || v.get<long long>() < 1 || v.get<long long>() > kMaxImageSide) {
      throw bad(std::string("'") + key + "' must be an integer in 1.." +
                std::to_string(kMaxImageSide) + got(key));
    }
    return static_cast<int>(v.get<long long>());
  };
  auto number = [&](const char* key) {
    const json& v = j.at(key);
    if (!v.is_number()) throw bad(std::string("'") + key + "' must be a number" + got(key));
    return v.get<double>();
  };
  const int width = size("width"), height = size("height");
  const double fx = number("fx"), fy = number("fy"), cx = number("cx"), cy = number("cy");
  const json& m = j.at("model");
  LensModel model = LensModel::kPinhole;
  if (m == "pinhole") {
    model = LensModel::kPinhole;
  } else if (m == "fisheye") {
    model = LensModel::kFisheye;
  } else {
    throw bad("'model' must be \"pinhole\" or \"fisheye\"" + got("model"));
  }
  const json& d = j.at("dist");
  if (!d.is_array()) throw bad("'dist' must be an array of numbers" + got("dist"));
  std::vector<double> dist;
  for (const auto& v : d) {
    if (!v.is_number()) throw bad("'dist' entries must be numbers, got " + v.dump());
    dist.push_back(v.get<double>());
  }
  try {
    return CameraModel(width, height, fx, fy, cx, cy, model, std::move(dist));
  } catch (const CameraModelError& e) {
    throw bad(e.what());
  }
}

std::string CameraModel::to_json_text() const {
  json j = {{"width", width_},
            {"height", height_},
            {"fx", fx_},
            {"fy", fy_},
            {"cx", cx_},
            {"cy", cy_},
            {"model", model_ == LensModel::kPinhole ? "pinhole" : "fisheye"},
            {"dist", dist_}};
  return j.dump(2);
}

Eigen::Vector2d CameraModel::distort_pinhole(const Eigen::Vector2d& xy,
                                             Eigen::Matrix2d* jac) const {
  const double x = xy.x(), y = xy.y();
  const double k1 = k_[0], k2 = k_[1], p1 = k_[2], p2 = k_[3], k3 = k_[4];
  const double r2 = x * x + y * y, r4 = r2 * r2, r6 = r4 * r2;
  const double radial = 1 + k1 * r2 + k2 * r4 + k3 * r6;
  const double xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x);
  const double yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y;
  if (jac) {
    // d radial / d r2
    const double drad = k1 + 2 * k2 * r2 + 3 * k3 * r4;
    const double drx = drad * 2 * x, dry = drad * 2 * y;  // d radial / dx, dy
    (*jac)(0, 0) = radial + x * drx + 2 * p1 * y + p2 * (2 * x + 4 * x);
    (*jac)(0, 1) = x * dry + 2 * p1 * x + p2 * 2 * y;
    (*jac)(1, 0) = y * drx + p1 * 2 * x + 2 * p2 * y;
    (*jac)(1, 1) = radial + y * dry + p1 * (2 * y + 4 * y) + 2 * p2 * x;
  }
  return {xd, yd};
}

Eigen::Vector2d CameraModel::distort_normalised(const Eigen::Vector2d& xy) const {
  if (model_ == LensModel::kPinhole) return distort_pinhole(xy, nullptr);
  const double r = xy.norm();
  if (r < 1e-8) return xy;  // OpenCV: scale 1 at the axis
  const double* k = k_;
  const double theta = std::atan(r);
  const double t2 = theta * theta;
  const double theta_d = theta * (1 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))));
  return xy * (theta_d / r);
}

bool CameraModel::project(const Eigen::Vector3d& p_cam, Eigen::Vector2d* pixel) const {
  if (!p_cam.allFinite() || p_cam.z() <= 0) return false;
  const double r = p_cam.head<2>().norm() / p_cam.z();
  if (!((model_ == LensModel::kPinhole ? r : std::atan(r)) < max_radius_)) return false;
  const Eigen::Vector2d xd = distort_normalised(p_cam.head<2>() / p_cam.z());
  if (!xd.allFinite()) return false;
  *pixel = {fx_ * xd.x() + cx_, fy_ * xd.y() + cy_};
  return true;
}

double CameraModel::compute_max_radius() const {
  // Smallest positive real root of d/dr [r * radial(r)] as a polynomial in s = r^2
  // (coefficients highest degree first), capped; the same rule as camera.py.
  std::vector<double> c;
  double cap;
  if (model_ == LensModel::kPinhole) {
    c = {7 * k_[4], 5 * k_[1], 3 * k_[0], 1.0};
    cap = kMaxPinholeRadius;
  } else {
    c = {9 * k_[3], 7 * k_[2], 5 * k_[1], 3 * k_[0], 1.0};
    cap = kMaxFisheyeTheta;
  }
  while (!c.empty() && c.front() == 0.0) c.erase(c.begin());
  const int n = static_cast<int>(c.size()) - 1;
  double best = cap;
  if (n >= 1) {
    Eigen::MatrixXd companion = Eigen::MatrixXd::Zero(n, n);
    for (int i = 0; i < n; ++i) companion(0, i) = -c[i + 1] / c[0];
    for (int i = 1; i < n; ++i) companion(i, i - 1) = 1.0;
    Eigen::EigenSolver<Eigen::MatrixXd> eig(companion, false);
    for (int i = 0; i < n; ++i) {
      const std::complex<double> root = eig.eigenvalues()(i);
      if (std::abs(root.imag()) < 1e-12 && root.real() > 0) {
        best = std::min(best, std::sqrt(root.real()));
      }
    }
  }
  return best;
}

bool CameraModel::undistort_pinhole(const Eigen::Vector2d& xd, Eigen::Vector2d* xy) const {
  if (dist_.empty()) {
    *xy = xd;
    return true;
  }
  // Gauss-Newton on distort(xy) = xd, started at the distorted point.
  Eigen::Vector2d x = xd;
  Eigen::Matrix2d jac;
  for (int i = 0; i < kMaxIterations; ++i) {
    const Eigen::Vector2d f = distort_pinhole(x, &jac) - xd;
    if (!f.allFinite()) return false;
    if (f.norm() < kSolveTolerance) {
      *xy = x;
      return true;
    }
    const double det = jac.determinant();
    if (!std::isfinite(det) || std::abs(det) < 1e-12) return false;
    x -= jac.inverse() * f;
  }
  const Eigen::Vector2d f = distort_pinhole(x, nullptr) - xd;
  if (f.norm() < 1e-9) {
    *xy = x;
    return true;
  }
  return false;
}

bool CameraModel::undistort_fisheye(const Eigen::Vector2d& xd, Eigen::Vector2d* xy) const {
  const double theta_d = xd.norm();
  if (theta_d < 1e-12) {
    *xy = xd;
    return true;
  }
  const double k1 = k_[0], k2 = k_[1], k3 = k_[2], k4 = k_[3];
  // Newton on theta (1 + k1 t^2 + k2 t^4 + k3 t^6 + k4 t^8) = theta_d.
  double theta = std::min(theta_d, 0.5 * kMaxFisheyeTheta);
  bool converged = false;
  for (int i = 0; i < kMaxIterations; ++i) {
    const double t2 = theta * theta, t4 = t2 * t2, t6 = t4 * t2, t8 = t6 * t2;
    const double f = theta * (1 + k1 * t2 + k2 * t4 + k3 * t6 + k4 * t8) - theta_d;
    const double df = 1 + 3 * k1 * t2 + 5 * k2 * t4 + 7 * k3 * t6 + 9 * k4 * t8;
    if (std::abs(f) < kSolveTolerance) {
      converged = true;
      break;
    }
    if (!std::isfinite(df) || std::abs(df) < 1e-12) return false;
    theta -= f / df;
    if (!std::isfinite(theta)) return false;
  }
  if (!converged || theta <= 0 || theta >= max_radius_) return false;
  *xy = xd * (std::tan(theta) / theta_d);
  return true;
}

bool CameraModel::undistort(const Eigen::Vector2d& pixel, Eigen::Vector2d* xy) const {
  if (!pixel.allFinite()) return false;
  const Eigen::Vector2d xd((pixel.x() - cx_) / fx_, (pixel.y() - cy_) / fy_);
  Eigen::Vector2d sol;
  const bool ok =
      model_ == LensModel::kPinhole ? undistort_pinhole(xd, &sol) : undistort_fisheye(xd, &sol);
  if (!ok) return false;
  // Valid field only: the answer must reproject onto the pixel.
  Eigen::Vector2d back;
  if (!project(Eigen::Vector3d(sol.x(), sol.y(), 1.0), &back) ||
      (back - pixel).norm() >= kUnprojectTolerancePx) {
    return false;
  }
  *xy = sol;
  return true;
}

bool CameraModel::pixel_ray(const Eigen::Vector2d& pixel, Eigen::Vector3d* ray) const {
  Eigen::Vector2d xy;
  if (!undistort(pixel, &xy)) return false;
  *ray = Eigen::Vector3d(xy.x(), xy.y(), 1.0).normalized();
  return true;
}

}  // namespace pt
