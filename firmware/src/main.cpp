// patterntrackd: the PatternTrack module daemon (see daemon.h for the command line).
#include <csignal>
#include <cstdio>
#include <string>
#include <vector>

#include "daemon.h"
#include "log.h"
#ifdef PT_HAVE_LIBCAMERA
#include <libcamera/camera_manager.h>
#include <libcamera/version.h>
#endif
#ifdef PT_HAVE_GPIOD
#include <gpiod.h>
#endif

namespace {
std::atomic<bool> g_stop{false};
void on_signal(int) { g_stop = true; }

// --version: what this build can drive. The "camera:" line is read by
// `patterntrack flash`, which refuses a daemon without camera support.
void print_version() {
  std::printf("patterntrackd %s\n", PT_FIRMWARE_VERSION);
#ifdef PT_HAVE_LIBCAMERA
  std::printf("camera: libcamera %d.%d.%d (loaded: %s)\n", LIBCAMERA_VERSION_MAJOR,
              LIBCAMERA_VERSION_MINOR, LIBCAMERA_VERSION_PATCH,
              libcamera::CameraManager::version().c_str());
#else
  std::printf("camera: none (built without libcamera)\n");
#endif
#ifdef PT_HAVE_GPIOD
  std::printf("gpio trigger: libgpiod %s\n", ::gpiod_version_string());
#else
  std::printf("gpio trigger: none (built without libgpiod)\n");
#endif
}
}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> args(argv + 1, argv + argc);
  if (args.size() == 1 && args[0] == "--version") {
    print_version();
    return 0;
  }
  pt::fw::DaemonOptions options;
  bool help = false;
  std::string error;
  if (!pt::fw::parse_args(args, &options, &help, &error)) {
    std::fprintf(stderr, "patterntrackd: %s\n%s", error.c_str(), pt::fw::usage().c_str());
    return 2;
  }
  if (help) {
    std::fputs(pt::fw::usage().c_str(), stdout);
    return 0;
  }
  struct sigaction sa {};
  sa.sa_handler = on_signal;
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  std::signal(SIGPIPE, SIG_IGN);
  try {
    return pt::fw::run_daemon(options, g_stop);
  } catch (const std::exception& e) {
    PT_ERROR("fatal: " << e.what());
    return 1;
  }
}
