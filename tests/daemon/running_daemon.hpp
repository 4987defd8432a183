#pragma once
// The daemon tests' in-process hbeamd: a Daemon running on its own thread.

#include "hbeam/daemon/daemon.hpp"  // first: Asio headers

#include <memory>
#include <thread>

#include "test_support.hpp"

namespace hbeam::daemon::test {

/// The daemon tests' configuration: five emulated stations at time_scale, every port ephemeral on
/// loopback, the record and the token in dir. Each test adds what it is about.
[[nodiscard]] inline DaemonConfig emulated_config(const TempDir& dir, double time_scale) {
  DaemonConfig c;
  c.emulate = true;
  c.time_scale = time_scale;
  c.status_port = 0;
  c.twin_port = 0;
  c.web_port = 0;
  c.db = dir.file("record.db");
  c.token_file = dir.file("token");
  return c;
}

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
