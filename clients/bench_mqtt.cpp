// hbeam-bench mqtt: what publishing a cell over Sparkplug B costs and gives, in one run. An in-process
// hbeamd --emulate runs the same job twice, without and with its edge node, on Debian's mosquitto
// (started here on an ephemeral loopback port unless --broker is given): the messages per second a cell
// publishes at the default rates (running and idle), the latency from a state change (pause/resume,
// timed from the status request that makes it) to a subscriber receiving the NDATA that says it, and the
// control step's p50/p99 with and without publishing. A state change is sampled at once (the
// daemon's event sink), so its latency is the MQTT path's, not the sampling period's.
#include "hbeam/daemon/daemon.hpp"  // first: Asio headers

#include <netinet/in.h>
#include <poll.h>
#include <pwd.h>
#include <signal.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "hbeam/clients/arg_walker.hpp"
#include "hbeam/mqtt/client.hpp"
#include "hbeam/sparkplug/cell_metrics.hpp"
#include "hbeam/sparkplug/host_view.hpp"
#include "hbeam/sparkplug/topic.hpp"

int bench_mqtt_main(int argc, char** argv);

namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;
namespace sp = hbeam::sparkplug;

constexpr const char* kUsage =
    "usage: hbeam-bench mqtt [--broker HOST:PORT] [--time-scale K] [--plates N] [--seed S] [--toggles N] [--json]\n"
    "  --broker HOST:PORT  an anonymous-access broker (default: start /usr/sbin/mosquitto on 127.0.0.1)\n"
    "  --time-scale K      the cell's time scale (default 10)\n"
    "  --plates N          plates of the measured job (default 8), seed S (default 2)\n"
    "  --toggles N         pause/resume state changes timed to the subscriber (default 40)\n";

// One JSON request line to the status port and its reply, over a blocking socket with a deadline.
std::optional<json> status_request(std::uint16_t port, const json& req) {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = htons(port);
  timeval tv{5, 0};
  ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
  ::setsockopt(fd, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof tv);
  std::optional<json> out;
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0) {
    const std::string line = req.dump() + "\n";
    if (::send(fd, line.data(), line.size(), MSG_NOSIGNAL) == static_cast<ssize_t>(line.size())) {
      std::string in;
      char buf[4096];
      while (in.find('\n') == std::string::npos) {
        const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
        if (n <= 0) break;
        in.append(buf, static_cast<std::size_t>(n));
      }
      if (in.find('\n') != std::string::npos) out = json::parse(in.substr(0, in.find('\n')), nullptr, false);
    }
  }
  ::close(fd);
  if (out && !out->is_object()) out.reset();
  return out;
}

// mosquitto on an ephemeral loopback port, anonymous (the bench measures, it guards nothing).
class Broker {
 public:
  explicit Broker(const std::filesystem::path& dir) : dir_(dir) {}
  ~Broker() {
    if (pid_ > 0) {
      ::kill(pid_, SIGTERM);
      int st = 0;
      ::waitpid(pid_, &st, 0);
    }
  }
  std::optional<std::string> start() {
    for (int attempt = 0; attempt < 5; ++attempt) {
      const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
      sockaddr_in a{};
      a.sin_family = AF_INET;
      a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
      socklen_t len = sizeof a;
      ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
      const unsigned port = ntohs(a.sin_port);
      ::close(fd);
      const std::string conf = (dir_ / "mosquitto.conf").string();
      std::ofstream(conf) << "listener " << port << " 127.0.0.1\nallow_anonymous true\npersistence false\n"
                          << "log_dest none\n";
      // Run as root it would drop to user mosquitto; naming the running user keeps it as it is.
      if (const passwd* pw = ::getpwuid(::geteuid())) std::ofstream(conf, std::ios::app) << "user " << pw->pw_name << "\n";
      pid_ = ::fork();
      if (pid_ == 0) {
        ::execl("/usr/sbin/mosquitto", "mosquitto", "-c", conf.c_str(), static_cast<char*>(nullptr));
        ::_exit(127);
      }
      for (int i = 0; i < 250; ++i) {
        const int c = ::socket(AF_INET, SOCK_STREAM, 0);
        a.sin_port = htons(static_cast<std::uint16_t>(port));
        const bool ok = ::connect(c, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
        ::close(c);
        if (ok) return "127.0.0.1:" + std::to_string(port);
        int st = 0;
        if (::waitpid(pid_, &st, WNOHANG) == pid_) {
          pid_ = -1;
          break;
        }
        std::this_thread::sleep_for(20ms);
      }
    }
    return std::nullopt;
  }

 private:
  std::filesystem::path dir_;
  pid_t pid_ = -1;
};

// A subscriber counting the node's messages and noting when each Cell/State value arrived.
class Watcher {
 public:
  Watcher(const std::string& broker, const std::string& group) : view_(group) {
    const auto b = hbeam::daemon::parse_broker(broker, "--broker");
    hbeam::mqtt::ClientOptions o;
    o.host = b.host;
    o.port = b.port;
    o.client_id = "bench-watcher-" + std::to_string(::getpid());
    hbeam::mqtt::Client::Handlers h;
    h.connected = [this, group] {
      (void)client_->subscribe(std::string(sp::kNamespace) + "/" + group + "/#", 0);
      connected_ = true;
    };
    h.message = [this](const hbeam::mqtt::Message& m) {
      const auto now = Clock::now();
      std::lock_guard lock(mutex_);
      ++messages_;
      (void)view_.on_message(m.topic, m.payload, 0);
      for (const auto& [id, n] : view_.nodes()) {
        const auto it = n.metrics.find("Cell/State");
        if (it != n.metrics.end() && std::holds_alternative<std::string>(it->second)) {
          const std::string& s = std::get<std::string>(it->second);
          if (s != last_state_) {
            last_state_ = s;
            changes_.push_back({s, now});
          }
        }
      }
    };
    client_ = std::make_unique<hbeam::mqtt::Client>(std::move(o), std::move(h));
    client_->start();
  }
  ~Watcher() { client_->stop(); }
  bool wait_connected() {
    for (int i = 0; i < 500 && !connected_; ++i) std::this_thread::sleep_for(10ms);
    return connected_;
  }
  std::uint64_t messages() {
    std::lock_guard lock(mutex_);
    return messages_;
  }
  // The first arrival of state at or after since.
  std::optional<Clock::time_point> arrival(const std::string& state, Clock::time_point since) {
    std::lock_guard lock(mutex_);
    for (const auto& [s, at] : changes_)
      if (s == state && at >= since) return at;
    return std::nullopt;
  }

 private:
  std::mutex mutex_;
  sp::HostView view_;
  std::uint64_t messages_ = 0;
  std::string last_state_;
  std::vector<std::pair<std::string, Clock::time_point>> changes_;
  std::atomic<bool> connected_{false};
  std::unique_ptr<hbeam::mqtt::Client> client_;
};

json quantiles(std::vector<double> v) {
  if (v.empty()) return nullptr;
  std::sort(v.begin(), v.end());
  const auto at = [&](double q) { return v[std::min(v.size() - 1, static_cast<std::size_t>(q * static_cast<double>(v.size())))]; };
  return {{"count", v.size()}, {"p50", at(0.5)}, {"p99", at(0.99)}, {"max", v.back()}};
}

struct Run {
  json step;              // latency.step of the status (p50_us, p99_us, max_us)
  double job_wall_s = 0;  // job start to done
  std::uint64_t messages = 0;   // seen by the watcher during the job
  double idle_per_s = 0;
  json latency_ms;
  json mqtt;
};

std::optional<Run> run_cell(const std::filesystem::path& dir, double scale, int plates, int seed, int toggles,
                            const std::string& broker, const std::string& tag) {
  hbeam::daemon::DaemonConfig cfg;
  cfg.emulate = true;
  cfg.time_scale = scale;
  cfg.status_port = 0;
  cfg.twin_port = 0;
  cfg.web_port = 0;
  cfg.db = (dir / (tag + ".db")).string();
  cfg.db_full_sync = false;
  cfg.token_file = (dir / (tag + ".token")).string();
  if (!broker.empty()) {
    cfg.mqtt.broker = broker;
    cfg.mqtt.group = "bench";
    cfg.mqtt.node = tag;
  }
  std::unique_ptr<Watcher> watcher;
  if (!broker.empty()) {
    watcher = std::make_unique<Watcher>(broker, "bench");
    if (!watcher->wait_connected()) return std::nullopt;
  }
  auto daemon = std::make_unique<hbeam::daemon::Daemon>(cfg, false);
  std::thread t([&] { (void)daemon->run(); });
  const auto port = daemon->status_port();
  const std::string token = daemon->token();
  Run r;
  auto start = [&](int n, int s) -> std::optional<std::int64_t> {
    for (int i = 0; i < 500; ++i) {
      const auto reply = status_request(port, {{"cmd", "job.start"}, {"token", token}, {"count", n}, {"seed", s}});
      if (reply && reply->value("ok", false)) return (*reply)["result"]["job"].get<std::int64_t>();
      std::this_thread::sleep_for(20ms);
    }
    return std::nullopt;
  };
  auto wait_done = [&](std::int64_t job) {
    for (int i = 0; i < 60000; ++i) {
      const auto st = status_request(port, {{"cmd", "status"}});
      if (st && (*st)["result"]["last_job"].is_object() && (*st)["result"]["last_job"]["id"] == job) return true;
      std::this_thread::sleep_for(10ms);
    }
    return false;
  };
  bool ok = false;
  if (const auto job = start(plates, seed)) {
    const auto t0 = Clock::now();
    const std::uint64_t m0 = watcher ? watcher->messages() : 0;
    ok = wait_done(*job);
    r.job_wall_s = std::chrono::duration<double>(Clock::now() - t0).count();
    r.messages = watcher ? watcher->messages() - m0 : 0;
    if (const auto st = status_request(port, {{"cmd", "status"}})) r.step = (*st)["result"]["latency"]["step"];
  }
  if (ok && watcher) {
    const std::uint64_t m0 = watcher->messages();
    std::this_thread::sleep_for(3s);
    r.idle_per_s = static_cast<double>(watcher->messages() - m0) / 3.0;
    // State changes: a long job paused and resumed; each change is taken when its reply is back.
    std::vector<double> ms;
    if (start(16, 1)) {
      std::this_thread::sleep_for(500ms);
      for (int i = 0; i < toggles; ++i) {
        const bool pause = i % 2 == 0;
        // From the request sent (the change happens between it and the reply; the NDATA may beat the
        // reply back): an upper bound of the change-to-subscriber latency by the request's transit.
        const auto at = Clock::now();
        const auto reply = status_request(port, {{"cmd", pause ? "job.pause" : "job.resume"}, {"token", token}});
        if (!reply || !reply->value("ok", false)) {
          std::this_thread::sleep_for(100ms);
          continue;
        }
        std::optional<Clock::time_point> got;
        for (int k = 0; k < 300 && !got; ++k) {
          got = watcher->arrival(pause ? "paused" : "running", at);
          if (!got) std::this_thread::sleep_for(1ms);
        }
        if (got) ms.push_back(std::max(0.0, std::chrono::duration<double, std::milli>(*got - at).count()));
        // Not a multiple of the sample period: the changes fall anywhere in it.
        std::this_thread::sleep_for(std::chrono::milliseconds(150 + (i * 37) % 50));
      }
    }
    r.latency_ms = quantiles(ms);
    r.mqtt = daemon->mqtt_metrics();
  }
  daemon->request_stop();
  t.join();
  if (!ok) return std::nullopt;
  return r;
}

}  // namespace

int bench_mqtt_main(int argc, char** argv) {
  std::string broker;
  double scale = 10.0;
  int plates = 8, seed = 2, toggles = 40;
  bool as_json = false;
  try {
    hbeam::clients::ArgWalker args(argc, argv);
    while (args.next()) {
      if (args.is("--broker")) {
        broker = args.value();
      } else if (args.is("--time-scale")) {
        scale = args.number();
      } else if (args.is("--plates")) {
        plates = args.whole<int>(1, 16);
      } else if (args.is("--seed")) {
        seed = args.whole<int>(0, 1000000);
      } else if (args.is("--toggles")) {
        toggles = args.whole<int>(2, 10000);
      } else if (args.is("--json")) {
        as_json = true;
      } else if (args.is("--help") || args.is("-h")) {
        std::cout << kUsage;
        return 0;
      } else {
        args.unknown();
      }
    }
  } catch (const hbeam::clients::ArgError& e) {
    std::cerr << "hbeam-bench mqtt: " << e.what() << "\n" << kUsage;
    return 2;
  }
  // The daemon's log to stderr: stdout carries the figures.
  spdlog::set_default_logger(spdlog::stderr_color_mt("hbeam-bench mqtt"));
  spdlog::set_level(spdlog::level::warn);
  const auto dir = std::filesystem::temp_directory_path() / ("hbeam-bench-mqtt-" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  int rc = 0;
  {
    Broker own(dir);
    if (broker.empty()) {
      const auto b = own.start();
      if (!b) {
        std::cerr << "hbeam-bench mqtt: cannot start /usr/sbin/mosquitto (apt-get install mosquitto)\n";
        return 1;
      }
      broker = *b;
    }
    try {
      const auto without = run_cell(dir, scale, plates, seed, toggles, "", "plain");
      const auto with = run_cell(dir, scale, plates, seed, toggles, broker, "cell");
      if (!without || !with) {
        std::cerr << "hbeam-bench mqtt: a run did not finish its job\n";
        rc = 1;
      } else {
        hbeam::daemon::MqttConfig defaults;
        const json out = {
            {"time_scale", scale},
            {"plates", plates},
            {"seed", seed},
            {"sample_hz", defaults.sample_hz},
            {"min_interval_ms", defaults.min_interval.count()},
            {"job_wall_s", with->job_wall_s},
            {"messages_per_s_running", static_cast<double>(with->messages) / with->job_wall_s},
            {"messages_per_s_idle", with->idle_per_s},
            {"state_change_to_subscriber_ms", with->latency_ms},
            {"step_us_without_mqtt", without->step},
            {"step_us_with_mqtt", with->step},
            {"mqtt", with->mqtt}};
        if (as_json) {
          std::cout << out.dump(2) << "\n";
        } else {
          std::cout << "messages/s per cell, running: " << out["messages_per_s_running"] << ", idle: "
                    << out["messages_per_s_idle"] << "\n"
                    << "state change -> subscriber, ms: " << out["state_change_to_subscriber_ms"] << "\n"
                    << "control step, us, without publishing: " << out["step_us_without_mqtt"]
                    << ", with: " << out["step_us_with_mqtt"] << "\n";
        }
      }
    } catch (const std::exception& e) {
      std::cerr << "hbeam-bench mqtt: " << e.what() << "\n";
      rc = 1;
    }
  }
  std::error_code ec;
  std::filesystem::remove_all(dir, ec);
  return rc;
}
