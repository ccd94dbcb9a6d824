#include "auth_counter.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cctype>
#include <cerrno>
#include <charconv>
#include <cstdio>
#include <cstring>

namespace pt::fw {
namespace {

constexpr char kRetired[] = "retired ";
constexpr std::size_t kKeyIdDigits = 16;

std::string errno_text(const std::string& what) { return what + ": " + std::strerror(errno); }

std::string folder_of(const std::string& path) {
  const auto slash = path.rfind('/');
  if (slash == std::string::npos) return ".";
  return slash == 0 ? "/" : path.substr(0, slash);
}

bool write_all(int fd, const std::string& text) {
  std::size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return false;
    done += static_cast<std::size_t>(n);
  }
  return true;
}

bool is_key_id(const std::string& s) {
  if (s.size() != kKeyIdDigits) return false;
  for (char c : s) {
    if (!std::isxdigit(static_cast<unsigned char>(c))) return false;
  }
  return true;
}

}  // namespace

std::string auth_key_id(const wire::AuthKey& key) {
  static constexpr char kLabel[] = "patterntrack auth counter key id";
  const auto mac =
      wire::hmac_sha256(key, reinterpret_cast<const uint8_t*>(kLabel), sizeof(kLabel) - 1);
  static constexpr char kHex[] = "0123456789abcdef";
  std::string id;
  for (std::size_t i = 0; i < kKeyIdDigits / 2; ++i) {
    id.push_back(kHex[mac[i] >> 4]);
    id.push_back(kHex[mac[i] & 15]);
  }
  return id;
}

AuthCounterState AuthCounterFile::load() const {
  const std::string where = "counter_file " + path_;
  const int fd = ::open(path_.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    if (errno == ENOENT) return {};
    throw AuthCounterError(errno_text(where + ": cannot read"));
  }
  std::string text;
  char buf[256];
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof(buf));
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      const std::string msg = errno_text(where + ": cannot read");
      ::close(fd);
      throw AuthCounterError(msg);
    }
    if (n == 0) break;
    text.append(buf, static_cast<std::size_t>(n));
    if (text.size() > 4096) break;  // far longer than any valid content
  }
  ::close(fd);
  while (!text.empty() && std::isspace(static_cast<unsigned char>(text.back()))) text.pop_back();
  if (text.empty()) throw AuthCounterError(where + ": empty (the last accepted counter is lost)");
  AuthCounterState st;
  if (text.rfind(kRetired, 0) == 0) {
    st.retired_key = text.substr(sizeof(kRetired) - 1);
    if (is_key_id(st.retired_key)) return st;
  } else {
    const char* end = text.data() + text.size();
    const auto r = std::from_chars(text.data(), end, st.last_counter);
    if (r.ec == std::errc() && r.ptr == end) return st;
  }
  throw AuthCounterError(where + ": garbled (" + std::to_string(text.size()) +
                         " bytes that are neither a decimal counter nor \"retired <key id>\")");
}

bool AuthCounterFile::store(uint64_t counter, std::string* error) const {
  return replace(std::to_string(counter) + "\n", error);
}

bool AuthCounterFile::store_retired(const std::string& key_id, std::string* error) const {
  return replace(kRetired + key_id + "\n", error);
}

bool AuthCounterFile::replace(const std::string& text, std::string* error) const {
  const std::string tmp = path_ + ".tmp";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
  if (fd < 0) {
    *error = errno_text("cannot write " + tmp);
    return false;
  }
  if (!write_all(fd, text) || ::fsync(fd) != 0) {
    *error = errno_text("cannot write " + tmp);
    ::close(fd);
    ::unlink(tmp.c_str());
    return false;
  }
  if (::close(fd) != 0) {
    *error = errno_text("cannot write " + tmp);
    ::unlink(tmp.c_str());
    return false;
  }
  if (std::rename(tmp.c_str(), path_.c_str()) != 0) {
    *error = errno_text("cannot replace " + path_);
    ::unlink(tmp.c_str());
    return false;
  }
  // The rename is durable once the folder's entry is on disk.
  const std::string dir = folder_of(path_);
  const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd < 0 || ::fsync(dfd) != 0) {
    *error = errno_text("cannot sync folder " + dir);
    if (dfd >= 0) ::close(dfd);
    return false;
  }
  ::close(dfd);
  return true;
}

}  // namespace pt::fw
