#pragma once
/// @file What hbeam-report --live needs to drive a live cell: hbeamd as a child process, and a
/// JSON-lines client of its status port. Every wait is bounded by a deadline.

#include <sys/types.h>

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

namespace hbeam::report {

/// hbeamd (or any program) as a child process with stdout and stderr in a log file; killed and
/// reaped at destruction.
class ChildProcess {
 public:
  /// Forks and runs `exe` with `args`; throws std::runtime_error when it cannot fork.
  ChildProcess(const std::filesystem::path& exe, const std::vector<std::string>& args,
               const std::filesystem::path& log);
  ~ChildProcess();
  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;

  /// The status port hbeamd logs ("status on ADDR:PORT"), or nullopt when it does not within the
  /// deadline or exits first.
  [[nodiscard]] std::optional<std::uint16_t> status_port(std::chrono::milliseconds deadline);
  /// True while the child has not exited.
  [[nodiscard]] bool running();
  /// SIGTERM, then SIGKILL after `grace`; returns the exit status (128 + signal when killed).
  int stop(std::chrono::milliseconds grace);
  /// The log's last `bytes` bytes.
  [[nodiscard]] std::string log_tail(std::size_t bytes = 600) const;

 private:
  std::optional<int> wait_exit(std::chrono::milliseconds deadline);
  std::filesystem::path log_;
  pid_t pid_ = -1;
  std::optional<int> exit_status_;
};

/// A client of hbeamd's status port: one JSON request line, one reply line, each bounded in time.
class LineClient {
 public:
  LineClient() = default;
  ~LineClient();
  LineClient(const LineClient&) = delete;
  LineClient& operator=(const LineClient&) = delete;

  /// Connects to 127.0.0.1:port; false (see error()) when it cannot within the deadline.
  [[nodiscard]] bool connect(std::uint16_t port, std::chrono::milliseconds deadline);
  /// Sends `request` and returns the reply, or nullopt (see error()) past the deadline or on a
  /// broken connection.
  [[nodiscard]] std::optional<nlohmann::json> request(const nlohmann::json& request, std::chrono::milliseconds deadline);
  /// Why the last call failed.
  [[nodiscard]] const std::string& error() const noexcept { return error_; }

 private:
  void close() noexcept;
  int fd_ = -1;
  std::string buffer_;
  std::string error_;
};

}  // namespace hbeam::report
