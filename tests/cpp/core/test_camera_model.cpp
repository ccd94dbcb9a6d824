// Camera model against OpenCV's own projection and undistortion (the reference
// the Python side uses), plus camera.json validation against the shared vectors.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <random>

#include "patterntrack/camera_model.h"

namespace {

using pt::CameraModel;
using pt::LensModel;

cv::Mat camera_matrix(const CameraModel& c) {
  return (cv::Mat_<double>(3, 3) << c.fx(), 0, c.cx(), 0, c.fy(), c.cy(), 0, 0, 1);
}

std::vector<cv::Point3d> random_points(int n, double max_xy, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> xy(-max_xy, max_xy), z(0.5, 3.0);
  std::vector<cv::Point3d> pts;
  for (int i = 0; i < n; ++i) {
    const double zz = z(rng);
    pts.emplace_back(xy(rng) * zz, xy(rng) * zz, zz);
  }
  return pts;
}

TEST(CameraModel, PinholeMatchesOpenCvProjectPoints) {
  const CameraModel cam(640, 360, 502.5, 498.0, 321.2, 178.9, LensModel::kPinhole,
                        {-0.21, 0.08, 0.0012, -0.0009, -0.015});
  const auto pts = random_points(200, 0.6, 1);
  std::vector<cv::Point2d> ref;
  std::vector<double> dist = cam.dist();
  cv::projectPoints(pts, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), camera_matrix(cam), dist, ref);
  for (std::size_t i = 0; i < pts.size(); ++i) {
    Eigen::Vector2d px;
    ASSERT_TRUE(cam.project({pts[i].x, pts[i].y, pts[i].z}, &px));
    EXPECT_NEAR(px.x(), ref[i].x, 1e-9);
    EXPECT_NEAR(px.y(), ref[i].y, 1e-9);
  }
}

TEST(CameraModel, FisheyeMatchesOpenCvFisheye) {
  const CameraModel cam(640, 480, 300.0, 301.0, 319.0, 241.0, LensModel::kFisheye,
                        {0.05, -0.02, 0.004, -0.001});
  const auto pts = random_points(200, 1.5, 2);
  std::vector<cv::Point2d> ref;
  cv::fisheye::projectPoints(pts, ref, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), camera_matrix(cam),
                             cam.dist());
  for (std::size_t i = 0; i < pts.size(); ++i) {
    Eigen::Vector2d px;
    ASSERT_TRUE(cam.project({pts[i].x, pts[i].y, pts[i].z}, &px));
    EXPECT_NEAR(px.x(), ref[i].x, 1e-8);
    EXPECT_NEAR(px.y(), ref[i].y, 1e-8);
  }
}

TEST(CameraModel, UndistortInvertsProjectionAndAgreesWithOpenCv) {
  for (LensModel m : {LensModel::kPinhole, LensModel::kFisheye}) {
    const CameraModel cam =
        m == LensModel::kPinhole
            ? CameraModel(640, 360, 500, 500, 319.5, 179.5, m, {-0.3, 0.1, 0.001, 0.002, -0.02})
            : CameraModel(640, 360, 320, 320, 319.5, 179.5, m, {0.03, -0.01, 0.002, 0.0});
    std::vector<cv::Point2d> pixels;
    for (double v = 0; v < 360; v += 40) {
      for (double u = 0; u < 640; u += 40) pixels.emplace_back(u, v);
    }
    std::vector<cv::Point2d> ref;
    const cv::TermCriteria crit(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 200, 1e-14);
    if (m == LensModel::kPinhole) {
      cv::undistortPoints(pixels, ref, camera_matrix(cam), cam.dist(), cv::noArray(), cv::noArray(),
                          crit);
    } else {
      cv::fisheye::undistortPoints(pixels, ref, camera_matrix(cam), cam.dist(), cv::noArray(),
                                   cv::noArray(), crit);
    }
    for (std::size_t i = 0; i < pixels.size(); ++i) {
      Eigen::Vector2d xy, back;
      ASSERT_TRUE(cam.undistort({pixels[i].x, pixels[i].y}, &xy));
      ASSERT_TRUE(cam.project({xy.x(), xy.y(), 1.0}, &back));
      EXPECT_NEAR(back.x(), pixels[i].x, 1e-7);
      EXPECT_NEAR(back.y(), pixels[i].y, 1e-7);
      EXPECT_NEAR(xy.x(), ref[i].x, 1e-6);
      EXPECT_NEAR(xy.y(), ref[i].y, 1e-6);
    }
  }
}

TEST(CameraModel, ValidFieldStopsWhereDistortionFolds) {
  // Strong barrel distortion: r (1 + k1 r^2) stops growing at r = 1 / sqrt(-3 k1).
  const double k1 = -0.3;
  const CameraModel cam(640, 360, 500, 500, 319.5, 179.5, LensModel::kPinhole, {k1});
  EXPECT_NEAR(cam.max_radius(), 1.0 / std::sqrt(-3 * k1), 1e-9);
  Eigen::Vector2d px;
  EXPECT_TRUE(cam.project({0.9 * cam.max_radius(), 0, 1}, &px));
  EXPECT_FALSE(cam.project({1.1 * cam.max_radius(), 0, 1}, &px));
  EXPECT_FALSE(cam.project({0, 0, -1}, &px));
  // A pixel beyond the fold's image has no valid inverse.
  Eigen::Vector2d xy;
  EXPECT_FALSE(cam.undistort({319.5 + 500 * 0.9, 179.5}, &xy));
}

TEST(CameraModel, JsonRoundTrip) {
  const CameraModel cam(640, 360, 500, 501, 319.5, 179.5, LensModel::kFisheye, {0.1, 0, 0, 0});
  const CameraModel back = CameraModel::from_json_text(cam.to_json_text(), "test");
  EXPECT_EQ(back.width(), 640);
  EXPECT_EQ(back.model(), LensModel::kFisheye);
  EXPECT_EQ(back.dist(), cam.dist());
}

// tests/vectors/camera: the verdicts and projections patterntrack.camera is held to
// as well (tests/python/test_camera.py).
TEST(CameraModel, CameraJsonVectors) {
  namespace fs = std::filesystem;
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(fs::path(PT_TEST_VECTORS_DIR) / "camera")) {
    if (e.path().extension() == ".json") files.push_back(e.path());
  }
  std::sort(files.begin(), files.end());
  int ok = 0, errors = 0;
  for (const fs::path& file : files) {
    SCOPED_TRACE(file.filename().string());
    std::ifstream in(file);
    const nlohmann::json v = nlohmann::json::parse(in);
    const std::string text = v.at("text"), origin = file.filename().string();
    if (v.at("verdict") == "error") {
      ++errors;
      try {
        CameraModel::from_json_text(text, origin);
        ADD_FAILURE() << "accepted";
      } catch (const pt::CameraModelError& e) {
        const std::string what = e.what();
        EXPECT_NE(what.find(origin), std::string::npos) << what;
        EXPECT_NE(what.find(v.at("error").get<std::string>()), std::string::npos) << what;
      }
      continue;
    }
    ++ok;
    const CameraModel cam = CameraModel::from_json_text(text, origin);
    EXPECT_NEAR(cam.max_radius(), v.at("max_radius").get<double>(), 1e-9);
    const auto& points = v.at("points");
    const auto& pixels = v.at("pixels");
    ASSERT_EQ(points.size(), pixels.size());
    for (std::size_t i = 0; i < points.size(); ++i) {
      const Eigen::Vector3d p(points[i][0], points[i][1], points[i][2]);
      Eigen::Vector2d px;
      const bool projects = cam.project(p, &px);
      if (pixels[i].is_null()) {
        EXPECT_FALSE(projects) << "point " << i;
        continue;
      }
      ASSERT_TRUE(projects) << "point " << i;
      EXPECT_NEAR(px.x(), pixels[i][0].get<double>(), 1e-7) << "point " << i;
      EXPECT_NEAR(px.y(), pixels[i][1].get<double>(), 1e-7) << "point " << i;
    }
  }
  EXPECT_GE(ok, 4);
  EXPECT_GE(errors, 15);
}

}  // namespace
