// Capture-folder reader: 8- and 16-bit frames, side files, and clear errors.
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <thread>
#include <vector>

#include "monotonic_clock.h"
#include "png_io.h"
#include "sources/capture_folder.h"
#include "sources/file_source.h"
#include "test_helpers.h"

namespace pt::fw {
namespace {

using test::TempDir;

void make_folder(const TempDir& d, int frames, int depth = CV_8U) {
  std::filesystem::create_directories(d.file("frames"));
  test::write_text(d.file("camera.json"), test::camera_json(64, 48));
  for (int i = 0; i < frames; ++i) {
    cv::Mat im(48, 64, depth, cv::Scalar(depth == CV_8U ? 10 + i : 1000 + i));
    char name[32];
    std::snprintf(name, sizeof(name), "frames/%06d.png", i);
    ASSERT_TRUE(cv::imwrite(d.file(name), im));
  }
}

TEST(CaptureFolder, ReadsFramesInOrderWithSideFiles) {
  TempDir d;
  make_folder(d, 3);
  cv::Mat depth(48, 64, CV_16U, cv::Scalar(1234));
  ASSERT_TRUE(cv::imwrite(d.file("frames/000001.depth.png"), depth));
  test::write_text(d.file("frames/000001.plane.json"), R"({"n": [0, 0.6, -0.8], "d": -1.5})");
  test::write_text(d.file("frames/000001.json"),
                   R"({"timestamp_s": 12.5, "exposure_s": 0.002, "row_time_s": 2e-5})");
  const CaptureFolder f = CaptureFolder::open(d.path());
  ASSERT_EQ(f.size(), 3u);
  EXPECT_EQ(f.camera().width(), 64);
  const CapturedFrame a = f.read(0);
  EXPECT_EQ(a.image.bit_depth, 8);
  EXPECT_EQ(a.image.view().at(5, 5), 10u);
  EXPECT_FALSE(a.surface.plane);
  EXPECT_FALSE(a.surface.depth);
  const CapturedFrame b = f.read(1);
  EXPECT_EQ(b.image.view().at(0, 0), 11u);
  ASSERT_TRUE(b.surface.depth);
  EXPECT_FLOAT_EQ(b.surface.depth->at(3, 3), 1.234f);
  ASSERT_TRUE(b.surface.plane);
  EXPECT_NEAR(b.surface.plane->n.z(), -0.8, 1e-12);
  EXPECT_NEAR(b.surface.plane->d, -1.5, 1e-12);
  EXPECT_EQ(*b.timestamp_ns, 12'500'000'000LL);
  EXPECT_EQ(*b.exposure_us, 2000u);
  EXPECT_EQ(*b.row_time_ns, 20000u);
}

// The shared cases of docs/capture-folder.md (tests/vectors/capture-folders/),
// the same verdicts as sdk/python/patterntrack/capture.py gives them.
TEST(CaptureFolder, SharedCasesGiveTheirExpectedVerdicts) {
  namespace fs = std::filesystem;
  int cases = 0;
  for (const auto& entry :
       fs::directory_iterator(std::string(PT_TEST_VECTORS_DIR) + "/capture-folders")) {
    if (!entry.is_directory()) continue;
    ++cases;
    const std::string name = entry.path().filename().string();
    SCOPED_TRACE(name);
    std::ifstream in(entry.path() / "expected.json");
    const nlohmann::json want = nlohmann::json::parse(in);
    std::optional<CaptureFolder> folder;
    std::string open_error;
    try {
      folder = CaptureFolder::open(entry.path().string());
    } catch (const CaptureFolderError& e) {
      open_error = e.what();
    }
    if (want["open"].is_object()) {
      const std::string needle = want["open"]["error"];
      EXPECT_FALSE(folder) << "opened";
      EXPECT_NE(open_error.find(needle), std::string::npos) << open_error;
      continue;
    }
    ASSERT_TRUE(folder) << open_error;
    ASSERT_EQ(folder->size(), want["frames"].size());
    for (std::size_t i = 0; i < folder->size(); ++i) {
      const auto& verdict = want["frames"][i];
      EXPECT_EQ(std::stoull(folder->frame_name(i)), verdict[0].get<uint64_t>());
      std::string error;
      try {
        folder->read(i);
      } catch (const CaptureFolderError& e) {
        error = e.what();
      }
      if (verdict[1].is_string()) {
        EXPECT_EQ(error, "") << "frame " << folder->frame_name(i);
      } else {
        const std::string needle = verdict[1]["error"];
        EXPECT_NE(error.find(needle), std::string::npos)
            << "frame " << folder->frame_name(i) << ": '" << error << "'";
      }
    }
  }
  EXPECT_GE(cases, 15);
}

TEST(CaptureFolder, Reads16BitFrames) {
  TempDir d;
  make_folder(d, 1, CV_16U);
  const CapturedFrame a = CaptureFolder::open(d.path()).read(0);
  EXPECT_EQ(a.image.bit_depth, 16);
  EXPECT_EQ(a.image.full_scale, 65535u);
  EXPECT_EQ(a.image.view().at(7, 7), 1000u);
}

// The sim source decodes ahead at start(): the frames it hands out are those of
// the folder even after the files are gone, bad frames are still reported one
// by one, and frames past the budget are read at hand-out.
TEST(FileSource, SimDecodesAheadWithinItsBudget) {
  TempDir d;
  make_folder(d, 4);
  cv::Mat depth(48, 64, CV_16U, cv::Scalar(1500));
  ASSERT_TRUE(cv::imwrite(d.file("frames/000000.depth.png"), depth));
  test::write_text(d.file("frames/000002.png"), "not a png");
  EXPECT_GT(default_sim_preload_bytes(), 0u);
  FileSource sim(d.path(), 0, false, true);
  sim.start();
  EXPECT_EQ(sim.preloaded_frames(), 4u);
  std::filesystem::remove_all(d.file("frames"));
  SourceFrame fr;
  std::string err;
  ASSERT_EQ(sim.next(&fr, 100, &err), NextStatus::kFrame);
  EXPECT_EQ(fr.image.at(5, 5), 10u);
  ASSERT_TRUE(fr.surface.depth);
  EXPECT_FLOAT_EQ(fr.surface.depth->at(1, 1), 1.5f);
  ASSERT_EQ(sim.next(&fr, 100, &err), NextStatus::kFrame);
  EXPECT_EQ(fr.image.at(5, 5), 11u);
  EXPECT_EQ(sim.next(&fr, 100, &err), NextStatus::kBadFrame);
  EXPECT_NE(err.find("000002"), std::string::npos) << err;
  ASSERT_EQ(sim.next(&fr, 100, &err), NextStatus::kFrame);
  EXPECT_EQ(fr.image.at(5, 5), 13u);
  EXPECT_EQ(sim.next(&fr, 100, &err), NextStatus::kEnd);

  // A budget of about two frames: the rest comes from the files at hand-out.
  TempDir d2;
  make_folder(d2, 4);
  FileSource part(d2.path(), 0, false, true);
  part.set_preload_bytes(2 * 64 * 48 + 2 * sizeof(CapturedFrame));
  part.start();
  EXPECT_EQ(part.preloaded_frames(), 2u);
  for (unsigned v = 10; v < 14; ++v) {
    ASSERT_EQ(part.next(&fr, 100, &err), NextStatus::kFrame) << err;
    EXPECT_EQ(fr.image.at(3, 3), v);
  }
  // A file source decodes nothing ahead by default.
  FileSource file(d2.path(), 0, false, false);
  file.start();
  EXPECT_EQ(file.preloaded_frames(), 0u);
}

// A paced sim source streams on like a sensor: a daemon more than
// drop_after_frames periods late loses the frames it missed (a sequence gap,
// timestamps still on the frame grid); it can be told when to start; a file
// replay keeps every frame.
TEST(FileSource, PacedSimLosesTheFramesALateDaemonMisses) {
  TempDir d;
  make_folder(d, 5);
  constexpr double kFps = 50.0;  // 20 ms per frame
  const int64_t period_ns = 20'000'000;
  FileSource sim(d.path(), kFps, true, true);
  sim.set_drop_after_frames(2);
  sim.start();
  std::string err;
  SourceFrame a, b, c;
  ASSERT_EQ(sim.next(&a, 0, &err), NextStatus::kFrame) << err;
  ASSERT_EQ(sim.next(&b, 0, &err), NextStatus::kFrame) << err;
  EXPECT_EQ(a.sequence, 0u);
  EXPECT_EQ(b.sequence, 1u);
  EXPECT_EQ(b.timestamp_ns - a.timestamp_ns, period_ns);        // stamped when due
  std::this_thread::sleep_for(std::chrono::milliseconds(400));  // 20 periods late
  ASSERT_EQ(sim.next(&c, 0, &err), NextStatus::kFrame) << err;
  const uint32_t gap = c.sequence - b.sequence - 1;
  EXPECT_GE(gap, 20u - 2u - 1u);
  EXPECT_EQ(sim.dropped(), gap);
  EXPECT_EQ(c.timestamp_ns - a.timestamp_ns, int64_t{c.sequence} * period_ns);
  // The stream loops over the 5 frames: the sequence names the frame it shows.
  EXPECT_EQ(c.image.at(5, 5), 10u + c.sequence % 5);

  // A stream told when to start hands out its first frame then, stamped then.
  FileSource later(d.path(), kFps, true, true);
  later.start();
  const int64_t start_ns = monotonic_now_ns() + 100'000'000;
  later.start_stream_at(start_ns);
  SourceFrame first, second;
  ASSERT_EQ(later.next(&first, 0, &err), NextStatus::kFrame) << err;
  EXPECT_EQ(first.timestamp_ns, start_ns);
  EXPECT_GE(monotonic_now_ns(), start_ns);
  later.start_stream_at(start_ns + 1'000'000'000);  // streaming already: ignored
  ASSERT_EQ(later.next(&second, 0, &err), NextStatus::kFrame) << err;
  EXPECT_EQ(second.timestamp_ns, start_ns + period_ns);

  FileSource file(d.path(), kFps, false, false);
  file.start();
  std::vector<uint32_t> seq;
  for (SourceFrame f; file.next(&f, 0, &err) == NextStatus::kFrame;) {
    seq.push_back(f.sequence);
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(seq, (std::vector<uint32_t>{0, 1, 2, 3, 4}));
}

TEST(CaptureFolder, FolderLevelErrorsAreClear) {
  TempDir d;
  EXPECT_THROW(CaptureFolder::open(d.file("missing")), CaptureFolderError);
  try {
    CaptureFolder::open(d.path());
    FAIL();
  } catch (const CaptureFolderError& e) {
    EXPECT_NE(std::string(e.what()).find("camera.json"), std::string::npos);
  }
  test::write_text(d.file("camera.json"), test::camera_json(64, 48));
  std::filesystem::create_directories(d.file("frames"));
  try {
    CaptureFolder::open(d.path());
    FAIL();
  } catch (const CaptureFolderError& e) {
    EXPECT_NE(std::string(e.what()).find("no NNNNNN.png"), std::string::npos);
  }
  test::write_text(d.file("camera.json"), "{\"width\": 64}");
  EXPECT_THROW(CaptureFolder::open(d.path()), CaptureFolderError);
}

TEST(CaptureFolder, BadFramesFailAloneWithTheFileName) {
  TempDir d;
  make_folder(d, 4);
  // Truncated PNG.
  {
    std::ifstream in(d.file("frames/000001.png"), std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), {});
    test::write_text(d.file("frames/000001.png"), bytes.substr(0, bytes.size() / 2));
  }
  // Wrong size and a colour image.
  ASSERT_TRUE(cv::imwrite(d.file("frames/000002.png"), cv::Mat(10, 10, CV_8U, cv::Scalar(3))));
  ASSERT_TRUE(
      cv::imwrite(d.file("frames/000003.png"), cv::Mat(48, 64, CV_8UC3, cv::Scalar(1, 2, 3))));
  test::write_text(d.file("frames/000000.plane.json"), R"({"n": [0, 0, 0], "d": 1})");
  const CaptureFolder f = CaptureFolder::open(d.path());
  for (int i = 0; i < 4; ++i) {
    try {
      f.read(i);
      FAIL() << i;
    } catch (const CaptureFolderError& e) {
      char name[16];
      std::snprintf(name, sizeof(name), "%06d", i);
      EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << e.what();
    }
  }
  // The file source reports each bad frame and moves on to the next.
  FileSource src(d.path(), 0, false, false);
  src.start();
  SourceFrame fr;
  std::string err;
  int bad = 0;
  NextStatus st;
  while ((st = src.next(&fr, 100, &err)) != NextStatus::kEnd) {
    EXPECT_EQ(st, NextStatus::kBadFrame);
    ++bad;
  }
  EXPECT_EQ(bad, 4);
}

}  // namespace
}  // namespace pt::fw

namespace pt::fw {
namespace {

TEST(PngReader, CorruptedFilesThrowNeverCrash) {
  test::TempDir d;
  cv::Mat im(37, 53, CV_16U);
  cv::randu(im, 0, 65535);
  ASSERT_TRUE(cv::imwrite(d.file("ok.png"), im));
  std::ifstream in(d.file("ok.png"), std::ios::binary);
  const std::string good((std::istreambuf_iterator<char>(in)), {});
  std::mt19937 rng(5);
  int failures = 0;
  for (int i = 0; i < 300; ++i) {
    std::string bytes = good;
    if (i % 3 == 0) {
      bytes.resize(rng() % bytes.size());  // truncated
    } else {
      for (int k = 0; k < 1 + i % 5; ++k)
        bytes[rng() % bytes.size()] ^= static_cast<char>(1 + rng() % 255);
    }
    test::write_text(d.file("bad.png"), bytes);
    try {
      const Image out = read_png_mono(d.file("bad.png"));
      EXPECT_EQ(out.bytes.size(),
                static_cast<std::size_t>(out.width) * out.height * (out.bit_depth / 8));
    } catch (const PngError&) {
      ++failures;
    }
  }
  EXPECT_GT(failures, 100);
}

}  // namespace
}  // namespace pt::fw
