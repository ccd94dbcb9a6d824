/* Stand-in for two kernel facilities this machine lacks and libcamera's
 * virtual camera needs. LD_PRELOADed into patterntrackd by the virtual-camera
 * tests; each replacement applies only where the real facility is missing.
 *
 * The media subsystem's sysfs directory. libcamera built without udev lists
 * media devices from /sys/bus/media/devices (or /sys/subsystem/..., or
 * /sys/class/...) and refuses to start its camera manager when none of them
 * exists, which is the case on a kernel without the media subsystem. When
 * opendir() of those paths fails with ENOENT it opens the directory named by
 * PATTERNTRACK_STANDIN_MEDIA_DIR instead: an empty one, the truth here (no
 * media device), so only pipeline handlers that need none (virtual) match.
 *
 * The udmabuf driver, where there is neither it nor a dma-heap (the virtual
 * pipeline allocates its frame buffers from one of them), when
 * PATTERNTRACK_STANDIN_UDMABUF is set. Two services:
 *  - open("/dev/udmabuf") + UDMABUF_CREATE, which turn a sealed memfd into a
 *    dma-buf: here the memfd itself is returned (dup), which maps the same
 *    pages, as the dma-buf would, for every user in this one process;
 *  - DMA_BUF_IOCTL_SYNC on such a buffer: CPU cache maintenance around CPU
 *    access, a no-op for memory that no device touches.
 * Everything else goes to the C library unchanged. */
#define _GNU_SOURCE
#include <dirent.h>
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <linux/dma-buf.h>
#include <linux/udmabuf.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <sys/types.h>

static int next_open(const char* name, const char* path, int flags, mode_t mode) {
  int (*fn)(const char*, int, ...) = (int (*)(const char*, int, ...))dlsym(RTLD_NEXT, name);
  return fn(path, flags, mode);
}

static int open_common(const char* name, const char* path, int flags, va_list ap) {
  mode_t mode = 0;
  if (flags & (O_CREAT | O_TMPFILE)) mode = va_arg(ap, mode_t);
  int fd = next_open(name, path, flags, mode);
  if (fd < 0 && errno == ENOENT && path && strcmp(path, "/dev/udmabuf") == 0 &&
      getenv("PATTERNTRACK_STANDIN_UDMABUF")) {
    fd = next_open(name, "/dev/null", O_RDWR | (flags & O_CLOEXEC), 0);
  }
  return fd;
}

int open(const char* path, int flags, ...) {
  va_list ap;
  va_start(ap, flags);
  int fd = open_common("open", path, flags, ap);
  va_end(ap);
  return fd;
}

int open64(const char* path, int flags, ...) {
  va_list ap;
  va_start(ap, flags);
  int fd = open_common("open64", path, flags, ap);
  va_end(ap);
  return fd;
}

/* The stand-in's udmabuf handle is /dev/null (character device 1:3), whose own
 * driver knows no UDMABUF_CREATE; every allocator instance opens its own. */
static int is_dev_null(int fd) {
  struct stat st;
  return fd >= 0 && fstat(fd, &st) == 0 && S_ISCHR(st.st_mode) && st.st_rdev == makedev(1, 3);
}

int ioctl(int fd, unsigned long request, ...) {
  va_list ap;
  va_start(ap, request);
  void* arg = va_arg(ap, void*);
  va_end(ap);
  if (request == UDMABUF_CREATE && is_dev_null(fd)) {
    const struct udmabuf_create* c = (const struct udmabuf_create*)arg;
    return fcntl((int)c->memfd, (c->flags & UDMABUF_FLAGS_CLOEXEC) ? F_DUPFD_CLOEXEC : F_DUPFD, 0);
  }
  int (*next)(int, unsigned long, ...) =
      (int (*)(int, unsigned long, ...))dlsym(RTLD_NEXT, "ioctl");
  int r = next(fd, request, arg);
  if (r < 0 && errno == ENOTTY && request == DMA_BUF_IOCTL_SYNC) return 0;
  return r;
}

static int is_media_sysfs_dir(const char* path) {
  return path && (strcmp(path, "/sys/subsystem/media/devices") == 0 ||
                  strcmp(path, "/sys/bus/media/devices") == 0 ||
                  strcmp(path, "/sys/class/media/devices") == 0);
}

DIR* opendir(const char* path) {
  DIR* (*next)(const char*) = (DIR * (*)(const char*)) dlsym(RTLD_NEXT, "opendir");
  DIR* dir = next(path);
  const char* standin = getenv("PATTERNTRACK_STANDIN_MEDIA_DIR");
  if (!dir && errno == ENOENT && standin && is_media_sysfs_dir(path)) return next(standin);
  return dir;
}
