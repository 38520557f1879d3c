#include "core/file_io.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/error.h"

namespace dd {

std::string read_file(const std::string& path) {
  std::error_code ec;
  // A folder opens as a stream on Linux and reads as nothing: say what it is instead.
  DD_CHECK(!std::filesystem::is_directory(path, ec), path, ": is a folder, not a file");
  std::ifstream in(path, std::ios::binary);
  DD_CHECK(in.good(), path, ": cannot open for reading (", std::strerror(errno), ")");
  std::ostringstream s;
  s << in.rdbuf();
  DD_CHECK(!in.bad(), path, ": read error");
  return s.str();
}

void write_file_atomic(const std::string& path, const std::string& bytes) {
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  DD_CHECK(fd >= 0, path, ": cannot create temporary file ", tmp, " (", std::strerror(errno), ")");
  size_t written = 0;
  while (written < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + written, bytes.size() - written);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const std::string why = std::strerror(errno);
      ::close(fd);
      ::unlink(tmp.c_str());
      throw_error(path, ": write failed (", why, ")");
    }
    written += static_cast<size_t>(n);
  }
  if (::fsync(fd) != 0 || ::close(fd) != 0) {
    const std::string why = std::strerror(errno);
    ::unlink(tmp.c_str());
    throw_error(path, ": fsync/close failed (", why, ")");
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string why = std::strerror(errno);
    ::unlink(tmp.c_str());
    throw_error(path, ": rename from ", tmp, " failed (", why, ")");
  }
  // fsync the folder so the new directory entry is durable.
  const size_t slash = path.find_last_of('/');
  const std::string dir = slash == std::string::npos ? "." : path.substr(0, slash + 1);
  const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (dfd >= 0) {
    ::fsync(dfd);
    ::close(dfd);
  }
}

void make_folder(const std::string& path) {
  DD_CHECK(!path.empty(), "an empty path was given for a folder");
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) return;
  DD_CHECK(!std::filesystem::exists(path, ec), path, ": exists and is not a folder");
  std::filesystem::create_directories(path, ec);
  DD_CHECK(!ec, path, ": cannot create the folder (", ec.message(), ")");
}

void append_file(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::app);
  DD_CHECK(out.good(), path, ": cannot open for appending (", std::strerror(errno), ")");
  out << text;
  out.flush();
  DD_CHECK(out.good(), path, ": write error (", std::strerror(errno), ")");
}

}  // namespace dd
