#pragma once
/// @file A file descriptor closed on every path out of its scope (the daemon's own files: secrets,
/// the bdSeq file, the record's WAL).

#include <unistd.h>

namespace hbeam::daemon::detail {

/// Owns one descriptor (-1: none) and closes it when destroyed; not copyable.
class UniqueFd {
 public:
  /// Takes fd (-1 for none).
  explicit UniqueFd(int fd = -1) noexcept : fd_(fd) {}
  ~UniqueFd() {
    if (fd_ >= 0) ::close(fd_);
  }
  UniqueFd(const UniqueFd&) = delete;
  UniqueFd& operator=(const UniqueFd&) = delete;
  /// Closes the one held and takes fd.
  void reset(int fd = -1) noexcept {
    if (fd_ >= 0) ::close(fd_);
    fd_ = fd;
  }
  /// The descriptor (-1: none).
  [[nodiscard]] int get() const noexcept { return fd_; }

 private:
  int fd_;
};

}  // namespace hbeam::daemon::detail
