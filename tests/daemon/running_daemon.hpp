#pragma once
// The daemon tests' in-process hbeamd: a Daemon running on its own thread.

#include "hbeam/daemon/daemon.hpp"  // first: Asio headers

#include <memory>
#include <thread>

namespace hbeam::daemon::test {

/// A daemon on its own thread (no signal handling); stopped as by SIGTERM and joined at destruction.
class RunningDaemon {
 public:
  /// Builds the daemon from c (throws as Daemon does) and runs it.
  explicit RunningDaemon(const DaemonConfig& c) : daemon_(std::make_unique<Daemon>(c, false)) {
    thread_ = std::thread([this] { exit_code_ = daemon_->run(); });
  }
  ~RunningDaemon() { stop(); }
  RunningDaemon(const RunningDaemon&) = delete;
  RunningDaemon& operator=(const RunningDaemon&) = delete;

  /// Stops and joins (once); returns run()'s exit code.
  int stop() {
    if (thread_.joinable()) {
      daemon_->request_stop();
      thread_.join();
    }
    return exit_code_;
  }
  /// The daemon.
  Daemon& operator*() { return *daemon_; }
  /// The daemon.
  Daemon* operator->() { return daemon_.get(); }

 private:
  std::unique_ptr<Daemon> daemon_;
  std::thread thread_;
  int exit_code_ = -1;
};

}  // namespace hbeam::daemon::test
