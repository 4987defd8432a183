#include "hbeam/daemon/daemon.hpp"

#include <spdlog/spdlog.h>
#include <systemd/sd-daemon.h>

#include <algorithm>
#include <csignal>
#include <filesystem>

#include "hbeam/daemon/cell.hpp"
#include "hbeam/daemon/control_protocol.hpp"
#include "hbeam/daemon/emulated_stations.hpp"
#include "hbeam/daemon/realtime.hpp"
#include "hbeam/daemon/health_check.hpp"
#include "hbeam/daemon/mqtt_edge_node.hpp"
#include "hbeam/daemon/production_record.hpp"
#include "hbeam/daemon/record_reader.hpp"
#include "hbeam/daemon/status_server.hpp"
#include "hbeam/daemon/telemetry_ticker.hpp"
#include "hbeam/daemon/twin_server.hpp"
#include "hbeam/daemon/web_server.hpp"
#include "hbeam/station/station_server.hpp"

namespace hbeam::daemon {

namespace asio = boost::asio;
using asio::ip::tcp;

namespace {

asio::ip::address parse_address(const std::string& text, const std::string& what) {
  boost::system::error_code ec;
  const auto a = asio::ip::make_address(text, ec);
  if (ec) throw ConfigError(what + ": not an IP address: '" + text + "'");
  return a;
}

}  // namespace

Daemon::Daemon(DaemonConfig config, bool handle_signals)
    : config_(std::move(config)), signals_(io_), watchdog_timer_(io_) {
  config_.validate();
  token_ = load_or_create_token(config_.token_file);

  std::array<tcp::endpoint, sim::kAgentCount> endpoints;
  if (config_.emulate) {
    station_io_ = std::make_unique<asio::io_context>();
    stations_ = make_emulated_stations(*station_io_, config_);
    for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
      endpoints[i] = stations_[i]->local_endpoint();
      spdlog::info("emulated station {} on 127.0.0.1:{}", config_.stations[i].name, endpoints[i].port());
    }
  } else {
    for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
      const auto& s = config_.stations[i];
      endpoints[i] = tcp::endpoint(parse_address(s.host, "stations." + s.name + ".host"), s.port);
    }
  }

  try {
    record_ = std::make_unique<ProductionRecord>(config_.db, config_.db_full_sync);
  } catch (const RecordError& e) {
    throw ConfigError(e.what());
  }
  cell_ = std::make_unique<Cell>(io_, config_, endpoints, *record_);

  StatusServer::Options so;
  so.max_line = config_.max_line;
  so.max_clients = config_.max_clients;
  so.idle_timeout = config_.client_idle_timeout;
  so.line_timeout = config_.client_line_timeout;
  so.write_timeout = config_.client_write_timeout;
  const tcp::endpoint status_ep(parse_address(config_.bind, "bind"), config_.status_port);
  // History is read on the reader's own thread and connection: a long record never stalls the loop.
  auto reader = std::make_shared<RecordReader>(config_.db);
  ControlHooks hooks;
  hooks.metrics_extra = [this] {
    // The servers' counters join the cell's metrics.
    nlohmann::json extra = nlohmann::json::object();
    if (status_) extra["status_server"] = status_->metrics();
    if (twin_) extra["twin"] = twin_->metrics();
    if (web_) extra["web"] = web_->metrics();
    if (mqtt_) extra["mqtt"] = mqtt_->metrics();
    return extra;
  };
  hooks.history = [this, reader](const HistoryQuery& query, const Reply& reply) {
    reader->async_history(
        query,
        [](HistoryPage page) {
          return history_reply(std::move(page)).dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
        },
        io_.get_executor(), [reply](std::string text) { reply.send_text(std::move(text)); });
  };
  try {
    status_ = std::make_unique<StatusServer>(
        io_, status_ep, so, [this, hooks](std::string_view line, const std::string& peer, const Reply& reply) {
          handle_control_line(*cell_, token_, hooks, line, peer, reply);
        });
  } catch (const boost::system::system_error& e) {
    throw ConfigError("status_port: cannot listen on " + config_.bind + ":" + std::to_string(config_.status_port) +
                      ": " + e.code().message());
  }
  status_port_ = status_->local_endpoint().port();

  TwinServer::Options to;
  to.telemetry_period = telemetry_period(config_.telemetry_hz, config_.time_scale);
  to.max_clients = config_.twin_max_clients;
  to.max_line = config_.max_line;
  to.line_timeout = config_.client_line_timeout;
  to.write_timeout = config_.client_write_timeout;
  to.remote_alerts = config_.twin_remote_alerts;
  const tcp::endpoint twin_ep(status_ep.address(), config_.twin_port);
  try {
    twin_ = std::make_unique<TwinServer>(
        io_, twin_ep, to, [this](const std::string& peer, const std::string& reason) {
          cell_->external_alert("twin " + peer, reason);
          return nlohmann::json{{"ok", true}, {"state", to_string(cell_->mode())}};
        });
  } catch (const boost::system::system_error& e) {
    throw ConfigError("twin_port: cannot listen on " + config_.bind + ":" + std::to_string(config_.twin_port) +
                      ": " + e.code().message());
  }
  twin_port_ = twin_->local_endpoint().port();

  // The web server: the page, the same stream as the twin's over /ws, /status, /metrics, /healthz.
  std::string web_root = config_.web_root;
  if (!web_root.empty() && !std::filesystem::is_directory(web_root)) {
    spdlog::warn("web_root '{}' is not a directory; using the default", web_root);
    web_root.clear();
  }
  if (web_root.empty()) web_root = default_web_root();
  if (web_root.empty()) spdlog::warn("web: no page files found; only /ws, /status, /metrics and /healthz are served");
  WebServer::Options wo;
  wo.web_root = web_root;
  wo.allowed_origins = config_.web_allowed_origins;
  wo.allowed_hosts = config_.web_hosts;
  wo.max_clients = config_.web_max_clients;
  wo.max_message = std::min<std::size_t>(config_.max_line, wo.max_message);
  wo.write_timeout = config_.client_write_timeout;
  WebServer::Callbacks wc;  // no telemetry callback: the daemon's ticker publishes it
  wc.status = [this] { return cell_->status(); };
  const auto stall_after = std::max<std::chrono::milliseconds>(
      std::chrono::milliseconds(1000),
      std::chrono::duration_cast<std::chrono::milliseconds>(20 * config_.step_period()));
  wc.health = [this, check = HealthCheck(stall_after)]() mutable { return check(cell_->metrics()); };
  wc.metrics_text = [this] {
    prometheus::MetricsSnapshot snap;
    snap.cell = cell_->metrics();
    snap.mode = to_string(cell_->mode());
    snap.histograms = &cell_->histograms();
    for (std::size_t i = 0; i < sim::kAgentCount; ++i) snap.station_names[i] = config_.stations[i].name;
    if (twin_) snap.twin = twin_->metrics();
    if (mqtt_) snap.mqtt = mqtt_->metrics();
    if (web_) {
      const auto c = web_->counters();
      snap.web = prometheus::ServerFigures{c.clients, c.telemetry_dropped, c.events_dropped, c.sent};
    }
    return prometheus::render_metrics(snap);
  };
  try {
    web_ = std::make_unique<WebServer>(io_, tcp::endpoint(status_ep.address(), config_.web_port), wo, wc);
  } catch (const boost::system::system_error& e) {
    throw ConfigError("web_port: cannot listen on " + config_.bind + ":" + std::to_string(config_.web_port) + ": " +
                      e.code().message());
  }
  web_port_ = web_->local_endpoint().port();
  telemetry_ = std::make_unique<TelemetryTicker>(io_, to.telemetry_period, [this] { publish_telemetry(); });

  if (config_.mqtt.enabled()) {
    const MqttCredentials credentials = config_.mqtt.credentials_file.empty()
                                            ? MqttCredentials{}
                                            : load_mqtt_credentials(config_.mqtt.credentials_file);
    // A command from the plant runs on the loop's thread through the status port's control protocol:
    // the same parser, token check, cell checks and log, with the broker as its origin.
    mqtt_ = std::make_unique<MqttEdgeNode>(
        config_.mqtt, credentials,
        [this](const sparkplug::CellCommand& command, const std::string& origin, MqttEdgeNode::Reply reply) {
          asio::post(io_, [this, command, origin, reply = std::move(reply)] {
            std::string error;
            const nlohmann::json request = plant_command_request(command, error);
            if (request.is_null()) return reply({{"ok", false}, {"error", error}});
            reply(handle_control_request(*cell_, token_, request.dump(), origin));
          });
        },
        bd_seq_file_for(config_.db));
    const auto period = std::chrono::nanoseconds(static_cast<std::int64_t>(1e9 / config_.mqtt.sample_hz));
    mqtt_sampler_ = std::make_unique<TelemetryTicker>(io_, period, [this] { sample_for_mqtt(); });
  }

  cell_->set_event_sink([this](const nlohmann::json& event) {
    const nlohmann::json e = twin_event(event, config_, started_);
    if (twin_) twin_->publish_event(e);
    if (web_) web_->publish_event(e);
    // A state change goes out at once, not at the next sample (the copy is the sampler's).
    if (mqtt_) sample_for_mqtt();
  });
  spdlog::info("hbeamd: status on {}:{}, twin on {}:{}, web on {}:{}, time scale {}, controller {}, record '{}'",
               config_.bind, status_port_, config_.bind, twin_port_, config_.bind, web_port_, config_.time_scale,
               cell_->controller_name(), config_.db);
  if (!web_root.empty()) spdlog::info("web: page files from '{}'", web_root);

  if (handle_signals) {
    signals_.add(SIGTERM);
    signals_.add(SIGINT);
    signals_.async_wait([this](const boost::system::error_code& ec, int signo) {
      if (ec) return;
      spdlog::info("hbeamd: signal {}, shutting down", signo);
      shutdown();
    });
  }
}

Daemon::~Daemon() {
  mqtt_sampler_.reset();
  mqtt_.reset();  // NDEATH and a clean disconnect when run() did not get to it
  if (station_io_) station_io_->stop();
  if (station_thread_.joinable()) station_thread_.join();
  telemetry_.reset();
  status_.reset();
  if (cell_) cell_->set_event_sink(nullptr);
  web_.reset();
  twin_.reset();
  cell_.reset();
  stations_.clear();
}

std::vector<tcp::endpoint> Daemon::emulated_endpoints() const {
  std::vector<tcp::endpoint> v;
  for (const auto& s : stations_) v.push_back(s->local_endpoint());
  return v;
}

nlohmann::json Daemon::mqtt_metrics() const { return mqtt_ ? mqtt_->metrics() : nlohmann::json(nullptr); }

// On the loop's thread: the cell into the edge node's slot. The step quantiles sort a copy of the
// ring, so they are taken once a second; the rest is a copy.
void Daemon::sample_for_mqtt() {
  const auto now = std::chrono::steady_clock::now();
  if (now - mqtt_latency_at_ >= std::chrono::seconds(1)) {
    const auto latency = cell_->step_latency();
    mqtt_sample_.loop_p50_us = latency.p50_us;
    mqtt_sample_.loop_p99_us = latency.p99_us;
    mqtt_latency_at_ = now;
  }
  fill_cell_sample(*cell_, mqtt_sample_);
  mqtt_->offer(mqtt_sample_);
}

void Daemon::request_stop() {
  stop_requested_ = true;
  asio::post(io_, [this] { shutdown(); });
}

// One sample of the robots per period, the same for both streams; with nobody listening nothing is built.
void Daemon::publish_telemetry() {
  const bool to_twin = twin_ && twin_->clients() > 0;
  const bool to_web = web_ && web_->clients() > 0;
  if (!to_twin && !to_web) return;
  nlohmann::json sample = cell_telemetry(*cell_, config_, started_);
  if (to_twin) twin_->publish_telemetry(sample);
  if (to_web) {
    sample["step_us"] = cell_->last_step().step_us;  // the page's latency plot
    web_->publish_telemetry(std::move(sample));
  }
}

void Daemon::arm_watchdog() {
  if (watchdog_usec_ == 0) return;
  watchdog_timer_.expires_after(std::chrono::microseconds(watchdog_usec_ / 2));
  watchdog_timer_.async_wait([this](const boost::system::error_code& ec) {
    if (ec || shutting_down_) return;
    // Fed from the I/O thread that runs the control loop: a stalled loop starves the watchdog.
    sd_notify(0, "WATCHDOG=1");
    arm_watchdog();
  });
}

int Daemon::run() {
  if (station_io_) {
    for (auto& s : stations_) s->start();
    station_thread_ = std::thread([this] {
      // The emulated stations stand in for machines with real-time controllers of their own.
      if (config_.realtime_priority > 0) (void)enter_realtime(config_.realtime_priority);
      auto guard = asio::make_work_guard(*station_io_);
      station_io_->run();
    });
  }
  status_->start();
  twin_->start();
  web_->start();
  telemetry_->start();
  if (mqtt_) {
    mqtt_->start();
    mqtt_sampler_->start();
  }
  cell_->start();
  if (sd_watchdog_enabled(0, &watchdog_usec_) <= 0) watchdog_usec_ = 0;
  arm_watchdog();
  sd_notifyf(0, "READY=1\nSTATUS=status port %u, twin port %u, web port %u", static_cast<unsigned>(status_port_),
             static_cast<unsigned>(twin_port_), static_cast<unsigned>(web_port_));
  if (stop_requested_) asio::post(io_, [this] { shutdown(); });
  // This thread runs the control loop. Threads started before keep their own policy; the workers
  // leave one they would inherit (realtime.hpp).
  if (config_.realtime_priority > 0) {
    if (auto ec = enter_realtime(config_.realtime_priority))
      spdlog::warn("realtime_priority {}: the control loop cannot run SCHED_FIFO ({}); it runs at normal priority "
                   "(grant CAP_SYS_NICE or LimitRTPRIO, docs/service.md)",
                   config_.realtime_priority, ec.message());
    else
      spdlog::info("control loop: SCHED_FIFO priority {}", config_.realtime_priority);
  }
  cell_->note_loop_priority(realtime_priority());
  io_.run();
  if (station_io_) {
    for (auto& s : stations_) s->stop();
    station_io_->stop();
  }
  if (station_thread_.joinable()) station_thread_.join();
  // Last: the record is flushed and the stations are SAFE whatever the broker does.
  if (mqtt_) mqtt_->stop();
  spdlog::info("hbeamd: stopped");
  return 0;
}

void Daemon::shutdown() {
  if (shutting_down_) return;
  shutting_down_ = true;
  sd_notify(0, "STOPPING=1");
  status_->stop();
  twin_->stop();
  web_->stop();
  telemetry_->stop();
  if (mqtt_sampler_) mqtt_sampler_->stop();
  watchdog_timer_.cancel();
  cell_->shutdown([this] {
    record_->checkpoint();
    boost::system::error_code ignored;
    signals_.cancel(ignored);
    io_.stop();
  });
}

}  // namespace hbeam::daemon
