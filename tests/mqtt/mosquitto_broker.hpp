#pragma once
// Debian's mosquitto as the tests' broker: a child process on an ephemeral loopback port, with a
// password file and an ACL, every file in a folder of the build tree. Run as root it would drop to
// user mosquitto, which cannot read a root-owned 0600 file: the config names the user the test runs
// as ("root" keeps root), so it works the same as root (CI) and not.

#include <fcntl.h>
#include <linux/close_range.h>
#include <netinet/in.h>
#include <pwd.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

namespace hbeam::mqtt::test {

/// A user of the test broker.
struct BrokerUser {
  std::string name;      ///< username
  std::string password;  ///< password
  std::string acl;       ///< its ACL lines ("topic readwrite spBv1.0/#"), one per line
};

/// The users every broker test knows. cell: the Sparkplug namespace; fleet: reads it, writes NCMD, DCMD
/// and its STATE; viewer: reads births only and may write nothing.
inline std::vector<BrokerUser> default_users() {
  return {{"cell", "cell-pass", "topic readwrite spBv1.0/#"},
          {"fleet", "fleet-pass",
           "topic read spBv1.0/#\ntopic write spBv1.0/+/NCMD/+\ntopic write spBv1.0/+/DCMD/+/+\n"
           "topic write spBv1.0/STATE/+"},
          {"viewer", "viewer-pass", "topic read spBv1.0/+/NBIRTH/+"}};
}

/// A free loopback TCP port (bound, read, released: the broker binds it next).
inline std::uint16_t free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  socklen_t len = sizeof a;
  std::uint16_t port = 0;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0 &&
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) == 0)
    port = ntohs(a.sin_port);
  ::close(fd);
  return port;
}

/// True when something accepts TCP on 127.0.0.1:port.
inline bool accepting(std::uint16_t port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = htons(port);
  const bool ok = ::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
  ::close(fd);
  return ok;
}

/// The broker process. start() picks a port the first time and keeps it across restarts.
class MosquittoBroker {
 public:
  /// Writes the password file (mosquitto_passwd), the ACL and the config into dir (created, 0700).
  explicit MosquittoBroker(std::filesystem::path dir, std::vector<BrokerUser> users = default_users())
      : dir_(std::move(dir)), users_(std::move(users)) {
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
    std::filesystem::permissions(dir_, std::filesystem::perms::owner_all);
    std::ofstream(file("passwd")).close();
    ::chmod(file("passwd").c_str(), 0600);
    std::ofstream acl(file("acl"));
    for (const auto& u : users_) {
      const std::string cmd = "mosquitto_passwd -b '" + file("passwd") + "' '" + u.name + "' '" + u.password + "'";
      ok_ = ok_ && std::system(cmd.c_str()) == 0;
      acl << "user " << u.name << "\n" << u.acl << "\n\n";
    }
    acl.close();
    ::chmod(file("acl").c_str(), 0600);
  }
  ~MosquittoBroker() { kill(); }
  MosquittoBroker(const MosquittoBroker&) = delete;
  MosquittoBroker& operator=(const MosquittoBroker&) = delete;

  /// Adds a TLS listener (before start()): a self-signed certificate for 127.0.0.1 made by openssl in the
  /// broker's folder (server.pem is then the clients' CA), and another one nobody signed with (other.pem)
  /// for a client that must refuse the broker. False when openssl failed.
  bool enable_tls() {
    const auto cert = [&](const std::string& name) {
      const std::string cmd = "openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=127.0.0.1 "
                              "-addext subjectAltName=IP:127.0.0.1 -keyout '" + file(name + ".key") + "' -out '" +
                              file(name + ".pem") + "' >/dev/null 2>&1";
      return std::system(cmd.c_str()) == 0;
    };
    tls_ = cert("server") && cert("other");
    return tls_;
  }
  /// The TLS listener's port (after start() with enable_tls()).
  [[nodiscard]] std::uint16_t tls_port() const noexcept { return tls_port_; }

  /// Starts the broker and waits (bounded) until it accepts connections; false when it did not.
  bool start(std::chrono::seconds deadline = std::chrono::seconds(10)) {
    if (!ok_) return false;
    for (int attempt = 0; attempt < 5; ++attempt) {
      if (port_ == 0 || attempt > 0) {
        if (fixed_port_) {
          // A restart on the same port: the old socket may linger a moment; try again on it.
          std::this_thread::sleep_for(std::chrono::milliseconds(200));
        } else {
          port_ = free_port();
          if (tls_) tls_port_ = free_port();
        }
      }
      write_config();
      spawn();
      const auto end = std::chrono::steady_clock::now() + deadline;
      while (std::chrono::steady_clock::now() < end) {
        if (exited()) break;
        if (accepting(port_)) {
          fixed_port_ = true;
          return true;
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
      }
      kill();
    }
    return false;
  }
  /// SIGKILL (a crash): no will is lost, every client's connection is cut.
  void kill() { signal_and_reap(SIGKILL); }
  /// SIGTERM, and reaped.
  void stop() { signal_and_reap(SIGTERM); }
  /// The port.
  [[nodiscard]] std::uint16_t port() const noexcept { return port_; }
  /// "127.0.0.1:PORT".
  [[nodiscard]] std::string address() const { return "127.0.0.1:" + std::to_string(port_); }
  /// The broker's log (its own, then what it printed before it could open it).
  [[nodiscard]] std::string log() const {
    std::stringstream ss;
    for (const char* name : {"mosquitto.log", "mosquitto.out"}) {
      std::ifstream in(file(name));
      ss << in.rdbuf();
    }
    return ss.str();
  }
  /// A path in the broker's folder.
  [[nodiscard]] std::string file(const std::string& name) const { return (dir_ / name).string(); }

 private:
  void write_config() {
    const passwd* pw = ::getpwuid(::geteuid());
    std::ofstream c(file("mosquitto.conf"));
    c << "listener " << port_ << " 127.0.0.1\n"
      << "allow_anonymous false\n"
      << "password_file " << file("passwd") << "\n"
      << "acl_file " << file("acl") << "\n"
      << "persistence false\n"
      << "log_dest file " << file("mosquitto.log") << "\n"
      << "log_type error\nlog_type warning\nlog_type notice\nlog_type information\n"
      << "connection_messages true\n"
      << "user " << (pw != nullptr ? pw->pw_name : "root") << "\n";
    if (tls_)
      c << "listener " << tls_port_ << " 127.0.0.1\n"
        << "certfile " << file("server.pem") << "\nkeyfile " << file("server.key") << "\n";
  }
  void spawn() {
    // Everything the child needs is made before the fork: a test forks with other threads running
    // (a daemon's, a client's), and the child may then only call async-signal-safe functions.
    const std::string out = file("mosquitto.out");
    const std::string conf = file("mosquitto.conf");
    pid_ = ::fork();
    if (pid_ == 0) {
      const int fd = ::open(out.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0600);
      if (fd < 0 || ::dup2(fd, 1) < 0 || ::dup2(fd, 2) < 0) ::_exit(126);
      if (::close_range(3, ~0U, 0) != 0) ::_exit(125);
      ::execl("/usr/sbin/mosquitto", "mosquitto", "-c", conf.c_str(), static_cast<char*>(nullptr));
      ::_exit(127);
    }
  }
  bool exited() {
    if (pid_ <= 0) return true;
    int status = 0;
    if (::waitpid(pid_, &status, WNOHANG) == pid_) {
      pid_ = -1;
      return true;
    }
    return false;
  }
  void signal_and_reap(int sig) {
    if (pid_ <= 0) return;
    ::kill(pid_, sig);
    const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    while (pid_ > 0 && std::chrono::steady_clock::now() < end) {
      if (exited()) return;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    if (pid_ > 0) {
      ::kill(pid_, SIGKILL);
      int status = 0;
      ::waitpid(pid_, &status, 0);
      pid_ = -1;
    }
  }

  std::filesystem::path dir_;
  std::vector<BrokerUser> users_;
  bool ok_ = true;
  std::uint16_t port_ = 0;
  bool fixed_port_ = false;
  bool tls_ = false;
  std::uint16_t tls_port_ = 0;
  pid_t pid_ = -1;
};

}  // namespace hbeam::mqtt::test
