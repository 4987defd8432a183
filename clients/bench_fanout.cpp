// hbeam-bench fanout: an in-process hbeamd (--emulate, high time scale, a job running) with N twin
// clients attached, most reading, a few never reading. Reports the control loop's step latency from the
// daemon's own metrics, the loop's step rate against the expected one, and the telemetry sent and
// dropped.
//
//   hbeam-bench fanout [--clients N] [--silent K] [--seconds S] [--time-scale K] [--json]

#include "hbeam/daemon/daemon.hpp"  // first: Asio headers

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <array>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "hbeam/clients/arg_walker.hpp"
#include "hbeam/clients/line_client.hpp"

int bench_fanout_main(int argc, char** argv);

namespace {

namespace asio = boost::asio;
using asio::ip::tcp;
using nlohmann::json;
using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

constexpr const char* kFanoutUsage =
    "usage: hbeam-bench fanout [--clients N] [--silent K] [--seconds S] [--time-scale K] [--json]\n"
    "  --clients N     twin clients (default 100)\n"
    "  --silent K      of which never read (default N/20, at least 1 when N > 0)\n"
    "  --seconds S     measured time after the clients are attached (default 5)\n"
    "  --time-scale K  daemon time scale (default 50)\n";

// Reading twin clients on their own thread: count the lines they receive.
class Readers {
 public:
  Readers(std::uint16_t port, std::size_t n) : guard_(asio::make_work_guard(io_)) {
    for (std::size_t i = 0; i < n; ++i) {
      auto s = std::make_shared<Session>(io_);
      sessions_.push_back(s);
      s->socket.async_connect({asio::ip::make_address_v4("127.0.0.1"), port},
                              [this, s](const boost::system::error_code& ec) {
                                if (ec) {
                                  ++failed_;
                                  return;
                                }
                                ++connected_;
                                read(s);
                              });
    }
    thread_ = std::thread([this] { io_.run(); });
  }
  ~Readers() { stop(); }
  Readers(const Readers&) = delete;
  Readers& operator=(const Readers&) = delete;
  void stop() {
    if (!thread_.joinable()) return;
    asio::post(io_, [this] {
      for (auto& s : sessions_) {
        boost::system::error_code ignored;
        s->socket.close(ignored);
      }
      guard_.reset();
    });
    thread_.join();
  }
  [[nodiscard]] std::size_t connected() const { return connected_; }
  [[nodiscard]] std::size_t failed() const { return failed_; }
  [[nodiscard]] std::uint64_t lines() const { return lines_; }

 private:
  struct Session {
    explicit Session(asio::io_context& io) : socket(io) {}
    tcp::socket socket;
    std::array<char, 65536> buf{};
  };
  void read(const std::shared_ptr<Session>& s) {
    s->socket.async_read_some(asio::buffer(s->buf), [this, s](const boost::system::error_code& ec, std::size_t n) {
      if (ec) return;
      std::uint64_t nl = 0;
      for (std::size_t i = 0; i < n; ++i) nl += s->buf[i] == '\n' ? 1U : 0U;
      lines_ += nl;
      read(s);
    });
  }
  asio::io_context io_;
  asio::executor_work_guard<asio::io_context::executor_type> guard_;
  std::vector<std::shared_ptr<Session>> sessions_;
  std::atomic<std::size_t> connected_{0};
  std::atomic<std::size_t> failed_{0};
  std::atomic<std::uint64_t> lines_{0};
  std::thread thread_;
};

std::uint64_t u64(const json& j, const char* key) {
  return j.contains(key) && j[key].is_number() ? j[key].get<std::uint64_t>() : 0U;
}

}  // namespace

int bench_fanout_main(int argc, char** argv) {
  std::size_t clients = 100;
  std::optional<std::size_t> silent_opt;
  double seconds = 5.0;
  double time_scale = 50.0;
  bool as_json = false;
  try {
    hbeam::clients::ArgWalker args(argc, argv);
    while (args.next()) {
      if (args.is("--clients")) {
        clients = args.whole<std::size_t>(0, 1000);
      } else if (args.is("--silent")) {
        silent_opt = args.whole<std::size_t>(0, 1000);
      } else if (args.is("--seconds")) {
        seconds = args.positive(3600.0, "seconds");
      } else if (args.is("--time-scale")) {
        time_scale = args.number();
      } else if (args.is("--json")) {
        as_json = true;
      } else if (args.is("--help") || args.is("-h")) {
        std::cout << kFanoutUsage;
        return 0;
      } else {
        args.unknown();
      }
    }
  } catch (const hbeam::clients::ArgError& e) {
    std::cerr << "hbeam-bench fanout: " << e.what() << "\n" << kFanoutUsage;
    return 2;
  }
  const std::size_t silent =
      std::min(clients, silent_opt.value_or(clients == 0 ? 0 : std::max<std::size_t>(1, clients / 20)));
  const std::size_t reading = clients - silent;

  spdlog::set_default_logger(spdlog::stderr_color_mt("hbeam-bench-fanout"));  // stdout is the figures (--json)
  spdlog::set_level(spdlog::level::warn);
  const auto dir = std::filesystem::temp_directory_path() / ("hbeam-bench-fanout-" + std::to_string(::getpid()));
  std::error_code fs_ec;
  std::filesystem::remove_all(dir, fs_ec);
  std::filesystem::create_directories(dir, fs_ec);
  if (fs_ec) {
    std::cerr << "hbeam-bench fanout: cannot create " << dir << ": " << fs_ec.message() << "\n";
    return 1;
  }

  hbeam::daemon::DaemonConfig cfg;
  cfg.emulate = true;
  cfg.time_scale = time_scale;
  cfg.status_port = 0;
  cfg.twin_port = 0;
  cfg.web_port = 0;
  cfg.db = (dir / "record.db").string();
  cfg.db_full_sync = false;
  cfg.token_file = (dir / "token").string();
  cfg.twin_max_clients = clients + 8;
  // The silent clients stay attached (and keep being dropped to) for the whole measurement.
  cfg.client_write_timeout = std::chrono::milliseconds(static_cast<std::int64_t>(seconds * 1000.0) + 60000);

  std::unique_ptr<hbeam::daemon::Daemon> daemon;
  try {
    daemon = std::make_unique<hbeam::daemon::Daemon>(cfg, false);
  } catch (const std::exception& e) {
    std::cerr << "hbeam-bench fanout: " << e.what() << "\n";
    return 1;
  }
  int rc = 0;
  std::thread daemon_thread([&] { (void)daemon->run(); });
  auto finish = [&](int code) {
    daemon->request_stop();
    daemon_thread.join();
    daemon.reset();
    std::filesystem::remove_all(dir, fs_ec);
    return code;
  };

  hbeam::clients::LineClient status_port;
  auto request = [&](const json& req) { return hbeam::clients::request_result(status_port, req, 10s); };
  if (status_port.connect(daemon->status_port(), 10s)) {
    std::cerr << "hbeam-bench fanout: cannot reach the daemon's status port\n";
    return finish(1);
  }
  // The emulated stations come up.
  bool ready = false;
  for (const auto end = Clock::now() + 20s; Clock::now() < end && !ready;) {
    auto st = request({{"cmd", "status"}});
    if (st) {
      ready = true;
      for (const auto& r : (*st)["robots"]) ready = ready && r["state"] == "OPERATIONAL";
    }
    if (!ready) std::this_thread::sleep_for(20ms);
  }
  if (!ready) {
    std::cerr << "hbeam-bench fanout: the emulated stations did not come up\n";
    return finish(1);
  }
  auto start_job = [&](std::uint64_t seed) {
    return request({{"cmd", "job.start"}, {"count", 8}, {"seed", seed}, {"token", daemon->token()}})
        .has_value();
  };
  std::uint64_t seed = 1;
  if (!start_job(seed)) {
    std::cerr << "hbeam-bench fanout: job.start refused\n";
    return finish(1);
  }

  // Attach the clients: the silent ones with the smallest receive buffer, so their queues fill soon.
  asio::io_context silent_io;
  std::vector<std::unique_ptr<tcp::socket>> silent_sockets;
  std::set<std::string> silent_peers;
  for (std::size_t i = 0; i < silent; ++i) {
    auto s = std::make_unique<tcp::socket>(silent_io);
    boost::system::error_code ec;
    s->open(tcp::v4(), ec);
    if (!ec) s->set_option(asio::socket_base::receive_buffer_size(4096), ec);
    if (!ec) s->connect({asio::ip::make_address_v4("127.0.0.1"), daemon->twin_port()}, ec);
    if (ec) {
      std::cerr << "hbeam-bench fanout: a silent client cannot connect: " << ec.message() << "\n";
      return finish(1);
    }
    silent_peers.insert("127.0.0.1:" + std::to_string(s->local_endpoint().port()));
    silent_sockets.push_back(std::move(s));
  }
  Readers readers(daemon->twin_port(), reading);
  for (const auto end = Clock::now() + 10s; Clock::now() < end && readers.connected() + readers.failed() < reading;)
    std::this_thread::sleep_for(10ms);
  if (readers.connected() != reading) {
    std::cerr << "hbeam-bench fanout: only " << readers.connected() << " of " << reading << " readers connected\n";
    return finish(1);
  }

  // Measure: a new job whenever one ends, so that the loop decides and dispatches throughout.
  const json m0 = request({{"cmd", "metrics"}}).value_or(json::object());
  const auto lines0 = readers.lines();
  const auto t0 = Clock::now();
  const auto t_end = t0 + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
  int jobs_started = 1;
  while (Clock::now() < t_end) {
    std::this_thread::sleep_for(std::min<Clock::duration>(200ms, t_end - Clock::now()));
    auto st = request({{"cmd", "status"}});
    if (st && (*st)["state"] == "idle" && start_job(++seed)) ++jobs_started;
  }
  const double wall = std::chrono::duration<double>(Clock::now() - t0).count();
  const json m1 = request({{"cmd", "metrics"}}).value_or(json::object());
  const auto lines = readers.lines() - lines0;
  readers.stop();

  if (!m1.contains("twin") || !m0.contains("twin")) {
    std::cerr << "hbeam-bench fanout: the daemon's metrics carry no twin counters\n";
    return finish(1);
  }
  const json& tw0 = m0["twin"];
  const json& tw1 = m1["twin"];
  const json lat = m1["latency"];
  const char* source = lat.contains("step") ? "step" : "read_five";
  const json& loop = lat[source];
  std::uint64_t silent_dropped = 0;
  std::uint64_t silent_sent = 0;
  for (const auto& e : tw1["per_client"]) {
    const auto peer = e.find("peer");  // find/get_ref: json::value trips GCC 12's -Wnull-dereference here
    if (peer != e.end() && peer->is_string() && silent_peers.count(peer->get_ref<const std::string&>()) > 0) {
      silent_dropped += u64(e, "telemetry_dropped");
      silent_sent += u64(e, "telemetry_sent");
    }
  }
  const double steps = static_cast<double>(u64(m1, "loop_steps") - u64(m0, "loop_steps"));
  const double expected = wall * cfg.time_scale / cfg.cell.dt;
  const json out = {
      {"benchmark", "fanout"},
      {"clients", clients},
      {"reading_clients", reading},
      {"silent_clients", silent},
      {"seconds", wall},
      {"time_scale", cfg.time_scale},
      {"telemetry_wall_hz",
       1e6 / static_cast<double>(std::max<std::uint64_t>(1, u64(tw1, "telemetry_period_us")))},
      {"loop_latency_source", source},
      {"loop_samples", u64(loop, "count")},
      {"loop_p50_us", u64(loop, "p50_us")},
      {"loop_p99_us", u64(loop, "p99_us")},
      {"loop_max_us", u64(loop, "max_us")},
      {"loop_steps", steps},
      {"loop_steps_expected", expected},
      {"loop_rate_ratio", expected > 0.0 ? steps / expected : 0.0},
      {"overruns", u64(m1, "overruns") - u64(m0, "overruns")},
      {"telemetry_built", u64(tw1, "telemetry_built") - u64(tw0, "telemetry_built")},
      {"telemetry_sent", u64(tw1, "telemetry_sent") - u64(tw0, "telemetry_sent")},
      {"telemetry_dropped", u64(tw1, "telemetry_dropped") - u64(tw0, "telemetry_dropped")},
      {"telemetry_dropped_silent_total", silent_dropped},
      {"telemetry_sent_silent_total", silent_sent},
      {"events_sent", u64(tw1, "events_sent") - u64(tw0, "events_sent")},
      {"events_dropped", u64(tw1, "events_dropped") - u64(tw0, "events_dropped")},
      {"closed_slow", u64(tw1, "closed_slow")},
      {"max_queued", u64(tw1, "max_queued")},
      {"queue_limit", u64(tw1, "queue_limit")},
      {"reader_lines", lines},
      {"jobs_started", jobs_started},
      {"hardware_threads", std::thread::hardware_concurrency()}};
  if (as_json) {
    std::cout << out.dump() << "\n";
  } else {
    std::printf(
        "fanout to %zu twin clients (%zu never read), %.1f s at time scale %.0f:\n"
        "  loop step (%s) p50 %llu us, p99 %llu us, max %llu us; %.0f steps of %.0f expected (%.1f%%), %llu overruns\n"
        "  telemetry: %llu built, %llu sent, %llu dropped (%llu to the silent clients); max queue %llu of %llu\n",
        clients, silent, wall, cfg.time_scale, source, static_cast<unsigned long long>(u64(loop, "p50_us")),
        static_cast<unsigned long long>(u64(loop, "p99_us")), static_cast<unsigned long long>(u64(loop, "max_us")),
        steps, expected, expected > 0.0 ? 100.0 * steps / expected : 0.0,
        static_cast<unsigned long long>(out["overruns"].get<std::uint64_t>()),
        static_cast<unsigned long long>(out["telemetry_built"].get<std::uint64_t>()),
        static_cast<unsigned long long>(out["telemetry_sent"].get<std::uint64_t>()),
        static_cast<unsigned long long>(out["telemetry_dropped"].get<std::uint64_t>()),
        static_cast<unsigned long long>(silent_dropped), static_cast<unsigned long long>(u64(tw1, "max_queued")),
        static_cast<unsigned long long>(u64(tw1, "queue_limit")));
  }
  silent_sockets.clear();
  return finish(rc);
}
