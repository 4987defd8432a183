#include "live_cell.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <regex>
#include <sstream>
#include <stdexcept>
#include <thread>

namespace hbeam::report {
namespace {

using Clock = std::chrono::steady_clock;

int remaining_ms(Clock::time_point end) {
  const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(end - Clock::now()).count();
  return left <= 0 ? 0 : static_cast<int>(std::min<long long>(left, 1'000'000));
}

std::string read_text(const std::filesystem::path& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

}  // namespace

ChildProcess::ChildProcess(const std::filesystem::path& exe, const std::vector<std::string>& args,
                           const std::filesystem::path& log)
    : log_(log) {
  // Everything the child needs is built before fork: only async-signal-safe calls after it.
  std::vector<std::string> words{exe.string()};
  words.insert(words.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& w : words) argv.push_back(w.data());
  argv.push_back(nullptr);
  const std::string log_path = log.string();
  pid_ = ::fork();
  if (pid_ < 0) throw std::runtime_error(std::string("fork: ") + std::strerror(errno));
  if (pid_ == 0) {
    const int fd = ::open(log_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
    if (fd < 0 || ::dup2(fd, 1) < 0 || ::dup2(fd, 2) < 0) ::_exit(126);
    ::execv(argv[0], argv.data());
    ::_exit(127);
  }
}

ChildProcess::~ChildProcess() {
  if (pid_ > 0 && !exit_status_) {
    ::kill(pid_, SIGKILL);
    (void)wait_exit(std::chrono::seconds(5));
  }
}

std::optional<int> ChildProcess::wait_exit(std::chrono::milliseconds deadline) {
  if (exit_status_) return exit_status_;
  const auto end = Clock::now() + deadline;
  do {
    int status = 0;
    const pid_t r = ::waitpid(pid_, &status, WNOHANG);
    if (r == pid_) {
      exit_status_ = WIFEXITED(status) ? WEXITSTATUS(status) : WIFSIGNALED(status) ? 128 + WTERMSIG(status) : -1;
      return exit_status_;
    }
    if (r < 0) {
      exit_status_ = -1;
      return exit_status_;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  } while (Clock::now() < end);
  return std::nullopt;
}

bool ChildProcess::running() { return !wait_exit(std::chrono::milliseconds(0)); }

int ChildProcess::stop(std::chrono::milliseconds grace) {
  if (!running()) return *exit_status_;
  ::kill(pid_, SIGTERM);
  if (const auto s = wait_exit(grace)) return *s;
  ::kill(pid_, SIGKILL);
  return wait_exit(std::chrono::seconds(5)).value_or(-1);
}

std::optional<std::uint16_t> ChildProcess::status_port(std::chrono::milliseconds deadline) {
  const std::regex re("status on [0-9.]+:([0-9]+)");
  const auto end = Clock::now() + deadline;
  while (true) {
    const std::string text = read_text(log_);
    std::smatch m;
    if (std::regex_search(text, m, re)) return static_cast<std::uint16_t>(std::stoi(m[1]));
    if (!running() || Clock::now() >= end) return std::nullopt;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

std::string ChildProcess::log_tail(std::size_t bytes) const {
  const std::string text = read_text(log_);
  return text.size() <= bytes ? text : text.substr(text.size() - bytes);
}

LineClient::~LineClient() { close(); }

void LineClient::close() noexcept {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
  buffer_.clear();
}

bool LineClient::connect(std::uint16_t port, std::chrono::milliseconds deadline) {
  close();
  const auto end = Clock::now() + deadline;
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(port);
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  // Retried until the deadline: the daemon may log its port a moment before it accepts.
  while (true) {
    fd_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
    if (fd_ < 0) {
      error_ = std::string("socket: ") + std::strerror(errno);
      return false;
    }
    int rc = ::connect(fd_, reinterpret_cast<const sockaddr*>(&addr), sizeof addr);
    if (rc != 0 && errno == EINPROGRESS) {
      pollfd p{fd_, POLLOUT, 0};
      if (::poll(&p, 1, remaining_ms(end)) == 1) {
        int err = 0;
        socklen_t len = sizeof err;
        ::getsockopt(fd_, SOL_SOCKET, SO_ERROR, &err, &len);
        rc = err == 0 ? 0 : -1;
        errno = err;
      } else {
        errno = ETIMEDOUT;
      }
    }
    if (rc == 0) return true;
    error_ = "connect 127.0.0.1:" + std::to_string(port) + ": " + std::strerror(errno);
    close();
    if (Clock::now() >= end) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
}

std::optional<nlohmann::json> LineClient::request(const nlohmann::json& request, std::chrono::milliseconds deadline) {
  if (fd_ < 0) {
    error_ = "not connected";
    return std::nullopt;
  }
  const auto end = Clock::now() + deadline;
  const std::string line = request.dump() + "\n";
  std::size_t sent = 0;
  while (sent < line.size()) {
    const ssize_t n = ::send(fd_, line.data() + sent, line.size() - sent, MSG_NOSIGNAL);
    if (n > 0) {
      sent += static_cast<std::size_t>(n);
      continue;
    }
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
      pollfd p{fd_, POLLOUT, 0};
      if (::poll(&p, 1, remaining_ms(end)) == 1) continue;
      error_ = "timed out sending the request";
    } else {
      error_ = std::string("send: ") + std::strerror(errno);
    }
    close();
    return std::nullopt;
  }
  while (true) {
    if (const auto nl = buffer_.find('\n'); nl != std::string::npos) {
      const std::string reply = buffer_.substr(0, nl);
      buffer_.erase(0, nl + 1);
      nlohmann::json j = nlohmann::json::parse(reply, nullptr, false);
      if (j.is_discarded() || !j.is_object()) {
        error_ = "a reply that is not a JSON object: " + reply.substr(0, 200);
        close();
        return std::nullopt;
      }
      return j;
    }
    pollfd p{fd_, POLLIN, 0};
    if (::poll(&p, 1, remaining_ms(end)) != 1) {
      error_ = "no reply in time";
      close();
      return std::nullopt;
    }
    char chunk[65536];
    const ssize_t n = ::recv(fd_, chunk, sizeof chunk, 0);
    if (n > 0) {
      buffer_.append(chunk, static_cast<std::size_t>(n));
    } else if (n == 0 || (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR)) {
      error_ = n == 0 ? "the daemon closed the connection" : std::string("recv: ") + std::strerror(errno);
      close();
      return std::nullopt;
    }
  }
}

}  // namespace hbeam::report
