#pragma once
// hbeamd as a child process for the daemon tests (HBEAMD_PATH is the built binary).

#include <linux/close_range.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <optional>
#include <regex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

namespace hbeam::daemon::test {

/// hbeamd as a child process writing its log to a file; SIGKILLed and reaped at destruction.
class HbeamdProcess {
 public:
  /// Forks and runs HBEAMD_PATH with args, its stdout and stderr going to the file log.
  HbeamdProcess(const std::vector<std::string>& args, const std::string& log) : log_(log) {
    pid_ = ::fork();
    if (pid_ == 0) {
      std::FILE* f = std::freopen(log.c_str(), "w", stdout);
      if (f == nullptr || ::dup2(::fileno(stdout), 2) < 0) ::_exit(126);
      // Nothing of the test's is inherited: Asio opens sockets without O_CLOEXEC, and a listener or
      // connection held open by hbeamd would keep a stopped station's port bound or a cut link half open.
      if (::close_range(3, ~0U, 0) != 0) ::_exit(125);
      std::vector<char*> argv;
      std::string exe = HBEAMD_PATH;
      argv.push_back(exe.data());
      std::vector<std::string> copy = args;
      for (auto& a : copy) argv.push_back(a.data());
      argv.push_back(nullptr);
      ::execv(exe.c_str(), argv.data());
      ::_exit(127);
    }
  }
  ~HbeamdProcess() {
    if (pid_ > 0 && !reaped_) {
      ::kill(pid_, SIGKILL);
      (void)wait_exit(std::chrono::seconds(5));
    }
  }
  HbeamdProcess(const HbeamdProcess&) = delete;
  HbeamdProcess& operator=(const HbeamdProcess&) = delete;

  /// The status port the daemon logged, once it has.
  [[nodiscard]] std::optional<std::uint16_t> status_port(std::chrono::seconds deadline) const {
    const std::regex re("status on [0-9.]+:([0-9]+)");
    const auto end = std::chrono::steady_clock::now() + deadline;
    while (std::chrono::steady_clock::now() < end) {
      const std::string text = log();
      std::smatch m;
      if (std::regex_search(text, m, re)) return static_cast<std::uint16_t>(std::stoi(m[1]));
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return std::nullopt;
  }
  void signal(int sig) const { ::kill(pid_, sig); }
  /// The exit status (WEXITSTATUS, or 128 + signal), or nullopt past the deadline.
  [[nodiscard]] std::optional<int> wait_exit(std::chrono::seconds deadline) {
    const auto end = std::chrono::steady_clock::now() + deadline;
    while (std::chrono::steady_clock::now() < end) {
      int status = 0;
      const pid_t r = ::waitpid(pid_, &status, WNOHANG);
      if (r == pid_) {
        reaped_ = true;
        if (WIFEXITED(status)) return WEXITSTATUS(status);
        if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
        return -1;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    return std::nullopt;
  }
  [[nodiscard]] std::string log() const {
    std::ifstream in(log_);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  }

 private:
  std::string log_;
  pid_t pid_ = -1;
  bool reaped_ = false;
};

}  // namespace hbeam::daemon::test
