#include "hbeam/daemon/twin_server.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string_view>
#include <vector>

#include "hbeam/daemon/cell.hpp"
#include "hbeam/daemon/line_framer.hpp"
#include "hbeam/daemon/outbound_queue.hpp"
#include "hbeam/daemon/stream_server.hpp"

namespace hbeam::daemon {

namespace asio = boost::asio;
using asio::ip::tcp;
using nlohmann::json;
using Clock = std::chrono::steady_clock;
using Message = OutboundQueue::Message;

namespace {

class TwinSession;

// Messages are serialised once and shared by every client's queue.
Message make_message(const json& j) {
  std::string text = j.dump(-1, ' ', false, json::error_handler_t::replace);
  text.push_back('\n');
  return std::make_shared<const std::string>(std::move(text));
}

json error_line(const std::string& message) { return {{"type", "error"}, {"error", message}}; }

// Most messages written by one gathered write.
constexpr std::size_t kMaxBatch = 64;

}  // namespace

struct TwinServer::Core : std::enable_shared_from_this<TwinServer::Core> {
  Core(asio::io_context& io, const tcp::endpoint& ep, Options o, AlertHandler a)
      : server(io, ep, {{o.max_clients, o.max_clients_per_peer, o.reserve_clients}, true, o.send_buffer_bytes}),
        options(o),
        alert(std::move(a)) {}
  void admit(tcp::socket socket, Lane lane);
  StreamServer<TwinSession> server;  // beyond max_clients, the reserve lane: one alert line each
  Options options;
  AlertHandler alert;
  Counters counters;
};

namespace {

class TwinSession : public std::enable_shared_from_this<TwinSession> {
 public:
  TwinSession(tcp::socket socket, const std::shared_ptr<TwinServer::Core>& core, Lane lane)
      : socket_(std::move(socket)),
        write_deadline_(socket_.get_executor()),
        reserve_deadline_(socket_.get_executor()),
        core_(core),
        lane_(lane),
        reader_(socket_.get_executor(), core->options.max_line),
        queue_(core->options.max_queued_events) {
    boost::system::error_code ec;
    const auto ep = socket_.remote_endpoint(ec);
    peer_ = ec ? std::string("?") : ep.address().to_string() + ":" + std::to_string(ep.port());
    if (!ec) address_ = ep.address();
  }

  // A reserve lane connection lives reserve_timeout at most: one alert line, then it closes.
  void start(std::uint64_t id) {
    id_ = id;
    if (lane_ == Lane::kReserve) {
      auto core = core_.lock();
      if (!core) return close();
      reserve_deadline_.arm(core->options.reserve_timeout, [self = shared_from_this()] {
        if (self->closed_) return;
        if (self->done_) return self->close();
        auto c = self->core_.lock();
        self->finish(error_line("too many twin clients (max " + std::to_string(c ? c->options.max_clients : 0) +
                                "): this connection may send one alert line, at once"));
      });
    }
    read();
  }

  void close() {
    if (closed_) return;
    closed_ = true;
    close_socket(socket_);
    write_deadline_.cancel();
    reserve_deadline_.cancel();
    reader_.cancel_deadline();
    queue_.clear();
    auto self = shared_from_this();  // the server may hold the last reference
    if (auto core = core_.lock()) core->server.forget(lane_, id_, served_);
  }

  [[nodiscard]] const asio::ip::address& address() const noexcept { return address_; }

  // An event or a reply: kept in order; when the queue is full the oldest is dropped.
  void push_event(Message m) {
    if (closed_ || close_after_write_) return;
    auto core = core_.lock();
    if (!core) return;
    if (queue_.push_event(std::move(m))) {
      ++events_dropped_;
      ++core->counters.events_dropped;
    }
    note_queue(*core);
    if (!writing_) write();
  }

  // Telemetry: only the newest waits; a replaced one is dropped.
  void push_telemetry(Message m) {
    if (closed_ || close_after_write_) return;
    auto core = core_.lock();
    if (!core) return;
    if (queue_.push_telemetry(std::move(m))) {
      ++telemetry_dropped_;
      ++core->counters.telemetry_dropped;
    }
    note_queue(*core);
    if (!writing_) write();
  }

  [[nodiscard]] json metrics() const {
    return {{"id", id_},
            {"peer", peer_},
            {"telemetry_sent", telemetry_sent_},
            {"telemetry_dropped", telemetry_dropped_},
            {"events_sent", events_sent_},
            {"events_dropped", events_dropped_},
            {"queued", queue_.size()}};
  }

 private:
  void note_queue(TwinServer::Core& core) {
    core.counters.max_queued = std::max(core.counters.max_queued, queue_.size());
  }

  void read() {
    socket_.async_read_some(asio::buffer(rx_), [self = shared_from_this()](const boost::system::error_code& ec,
                                                                          std::size_t n) {
      if (self->closed_) return;
      if (ec) {
        if (!is_normal_close(ec)) spdlog::debug("twin client {} read error: {}", self->peer_, ec.message());
        return self->close();
      }
      self->consume(std::string_view(self->rx_.data(), n));
      if (!self->closed_ && !self->done_) self->read();
    });
  }

  void consume(std::string_view data) {
    auto core = core_.lock();
    if (!core) return close();
    reader_.consume(
        data, [this] { return !closed_ && !done_; }, [this, &core](const std::string& line) { handle(*core, line); },
        [this, &core](const std::string& error) { refuse_line(*core, error_line(error)); });
    update_line_deadline(*core);
  }

  // The line deadline runs from a line's first byte to its end; trickling bytes cannot extend it.
  void update_line_deadline(TwinServer::Core& core) {
    if (closed_ || lane_ == Lane::kReserve) return;  // the reserve lane has its own, shorter deadline
    reader_.update_deadline(core.options.line_timeout, [self = shared_from_this()] {
      if (self->closed_) return;
      auto c = self->core_.lock();
      if (!c) return self->close();
      ++c->counters.line_timeouts;
      spdlog::warn("twin client {}: line not finished within {} ms: closed", self->peer_,
                   c->options.line_timeout.count());
      self->finish(error_line(line_timeout_refusal(c->options.line_timeout)));
    });
  }

  // A line that is not a message: an error line; the reserve lane's one line is then used up.
  void refuse_line(TwinServer::Core& core, const json& error) {
    ++core.counters.errors;
    if (lane_ == Lane::kReserve) return finish(error);
    push_event(make_message(error));
  }

  // The last message to this client: written, then the connection closes.
  void finish(const json& message) {
    push_event(make_message(message));
    done_ = true;
    close_after_write_ = true;  // nothing more is queued: the connection closes once this is written
  }

  void handle(TwinServer::Core& core, const std::string& line) {
    // A stray byte (in a reason, say) must not turn an alert into "malformed JSON".
    const json req = json::parse(is_valid_utf8(line) ? line : repair_utf8(line), nullptr, false);
    std::string error;
    const bool alert = req.is_object() && req.contains("type") && req["type"] == "alert";
    if (lane_ == Lane::kReserve && !alert) {
      return finish(error_line("too many twin clients (max " + std::to_string(core.options.max_clients) +
                               "): only an alert is served on this connection"));
    }
    if (req.is_discarded()) {
      error = "malformed JSON";
    } else if (!req.is_object()) {
      error = "a client line is a JSON object";
    } else if (!req.contains("type") || !req["type"].is_string()) {
      error = "missing \"type\" (\"alert\" or \"ping\")";
    } else if (req["type"] == "ping") {
      return push_event(make_message({{"type", "pong"}}));
    } else if (alert) {
      if (!core.options.remote_alerts && !is_loopback_peer(address_)) {
        ++core.counters.alerts_refused;
        spdlog::warn("twin client {}: alert refused: alerts from other hosts are off (twin_remote_alerts)", peer_);
        error = "alerts from other hosts are off (twin_remote_alerts); send {\"cmd\":\"estop\"} to the status port";
        if (lane_ == Lane::kReserve) return finish(error_line(error));
      } else {
        // A stop is never refused for its payload: a bad reason is replaced, and that is logged.
        const auto it = req.find("reason");
        StopReason reason = sanitize_stop_reason(it == req.end() ? nullptr : &*it);
        if (it == req.end()) reason.text = "collision-risk alert";
        if (!reason.problem.empty())
          spdlog::warn("twin client {}: alert: {}; recorded as '{}'", peer_, reason.problem, reason.text);
        ++core.counters.alerts;
        spdlog::warn("twin client {}: collision-risk alert: {}", peer_, reason.text);
        json reply = core.alert ? core.alert(peer_, reason.text) : json::object();
        if (!reply.is_object()) reply = json::object();
        reply["type"] = "alert.ack";
        reply["reason"] = reason.text;
        if (!reason.problem.empty()) reply["reason_replaced"] = reason.problem;
        if (lane_ == Lane::kReserve) {
          served_ = true;
          ++core.counters.reserve_served;
          return finish(reply);
        }
        return push_event(make_message(reply));
      }
    } else {
      error = "unknown type '" + req["type"].get<std::string>() + "' (\"alert\" or \"ping\")";
    }
    ++core.counters.errors;
    push_event(make_message(error_line(error)));
  }

  void write() {
    auto core = core_.lock();
    if (!core || closed_) return;
    if (queue_.empty()) {
      if (close_after_write_) close();
      return;
    }
    writing_ = true;
    inflight_.clear();
    buffers_.clear();
    inflight_events_ = 0;
    while (queue_.events() > 0 && inflight_.size() < kMaxBatch) {
      inflight_.push_back(queue_.pop_event());
      ++inflight_events_;
    }
    Message telemetry = queue_.take_telemetry();
    inflight_telemetry_ = telemetry != nullptr;
    if (telemetry) inflight_.push_back(std::move(telemetry));
    for (const auto& m : inflight_) buffers_.emplace_back(m->data(), m->size());
    write_deadline_.arm(core->options.write_timeout, [self = shared_from_this()] {
      if (self->closed_) return;
      if (auto c = self->core_.lock()) ++c->counters.closed_slow;
      spdlog::warn("twin client {} does not read: closed by the write deadline", self->peer_);
      self->close();
    });
    asio::async_write(socket_, buffers_, [self = shared_from_this()](const boost::system::error_code& ec, std::size_t) {
      self->write_deadline_.cancel();
      self->writing_ = false;
      if (self->closed_) return;
      if (ec) {
        if (!is_normal_close(ec)) spdlog::debug("twin client {} write error: {}", self->peer_, ec.message());
        return self->close();
      }
      if (auto c = self->core_.lock()) {
        c->counters.events_sent += self->inflight_events_;
        c->counters.telemetry_sent += self->inflight_telemetry_ ? 1U : 0U;
      }
      self->events_sent_ += self->inflight_events_;
      self->telemetry_sent_ += self->inflight_telemetry_ ? 1U : 0U;
      self->inflight_.clear();
      self->write();
    });
  }

  tcp::socket socket_;
  Deadline write_deadline_;
  Deadline reserve_deadline_;   // reserve lane: the whole life
  std::weak_ptr<TwinServer::Core> core_;
  Lane lane_;
  std::uint64_t id_ = 0;  // in core's server, on lane_
  std::string peer_;
  asio::ip::address address_;
  bool done_ = false;        // no more lines are read
  bool served_ = false;      // reserve lane: its alert was served
  bool close_after_write_ = false;
  std::array<char, 4096> rx_{};
  LineReader reader_;  // the line deadline: normal lane only
  OutboundQueue queue_;  // the slow-client rule
  std::vector<Message> inflight_;
  std::vector<asio::const_buffer> buffers_;
  std::size_t inflight_events_ = 0;
  bool inflight_telemetry_ = false;
  bool writing_ = false;
  bool closed_ = false;
  std::uint64_t telemetry_sent_ = 0;
  std::uint64_t telemetry_dropped_ = 0;
  std::uint64_t events_sent_ = 0;
  std::uint64_t events_dropped_ = 0;
};

}  // namespace

// A reserve lane connection is not a viewer (no telemetry): it may send one alert within
// reserve_timeout, then it closes.
void TwinServer::Core::admit(tcp::socket socket, Lane lane) {
  if (lane == Lane::kNormal) ++counters.accepted;
  auto s = std::make_shared<TwinSession>(std::move(socket), shared_from_this(), lane);
  s->start(server.add(lane, s, s->address()));
}

TwinServer::TwinServer(asio::io_context& io, const tcp::endpoint& endpoint, Options options, AlertHandler alert)
    : core_(std::make_shared<Core>(io, endpoint, options, std::move(alert))) {
  if (options.telemetry_period <= std::chrono::nanoseconds::zero())
    throw std::invalid_argument("TwinServer: telemetry_period must be positive");
  if (options.max_clients == 0 || options.max_queued_events == 0 || options.max_line == 0)
    throw std::invalid_argument("TwinServer: max_clients, max_queued_events and max_line must be positive");
}

TwinServer::~TwinServer() { stop(); }

void TwinServer::start() {
  std::weak_ptr<Core> weak = core_;
  core_->server.start([weak](tcp::socket socket, Lane lane) {
    if (auto core = weak.lock()) core->admit(std::move(socket), lane);
  });
}

void TwinServer::stop() { core_->server.stop(); }

void TwinServer::publish_event(const json& event) {
  if (core_->server.stopped() || core_->server.empty()) return;
  json e = event.is_object() ? event : json{{"value", event}};
  e["type"] = "event";
  const Message m = make_message(e);
  for (const auto& s : core_->server.sessions()) s->push_event(m);  // a copy: a write may close a session
}

void TwinServer::publish_telemetry(json body) {
  if (core_->server.stopped() || core_->server.empty() || !body.is_object()) return;  // nobody listens
  body["type"] = "telemetry";
  body["seq"] = ++core_->counters.telemetry_built;
  const Message m = make_message(body);
  for (const auto& s : core_->server.sessions()) s->push_telemetry(m);  // a copy: a write may close a session
}

tcp::endpoint TwinServer::local_endpoint() const { return core_->server.local_endpoint(); }
std::size_t TwinServer::clients() const noexcept { return core_->server.size(); }

TwinServer::Counters TwinServer::counters() const {
  Counters c = core_->counters;
  c.clients = core_->server.size();
  c.rejected = core_->server.reserve_refused();
  c.accept_backoffs = core_->server.accept_backoffs();
  return c;
}

json TwinServer::metrics() const {
  const Counters c = counters();
  json per_client = json::array();
  for (const auto& s : core_->server.sessions()) per_client.push_back(s->metrics());
  return {{"clients", c.clients},
          {"accepted", c.accepted},
          {"rejected", c.rejected},
          {"reserve_served", c.reserve_served},
          {"line_timeouts", c.line_timeouts},
          {"alerts_refused", c.alerts_refused},
          {"accept_backoffs", c.accept_backoffs},
          {"closed_slow", c.closed_slow},
          {"telemetry_built", c.telemetry_built},
          {"telemetry_sent", c.telemetry_sent},
          {"telemetry_dropped", c.telemetry_dropped},
          {"events_sent", c.events_sent},
          {"events_dropped", c.events_dropped},
          {"dropped", c.telemetry_dropped + c.events_dropped},
          {"alerts", c.alerts},
          {"errors", c.errors},
          {"max_queued", c.max_queued},
          {"queue_limit", core_->options.max_queued_events + 1},
          {"telemetry_period_us",
           std::chrono::duration_cast<std::chrono::microseconds>(core_->options.telemetry_period).count()},
          {"per_client", per_client}};
}

std::chrono::nanoseconds telemetry_period(double hz, double time_scale) noexcept {
  const double wall_hz = std::min(hz * time_scale, kMaxTelemetryWallHz);
  if (!(wall_hz > 0.0)) return std::chrono::seconds(1);
  return std::chrono::nanoseconds(static_cast<std::int64_t>(std::llround(1e9 / wall_hz)));
}

double cell_seconds(const DaemonConfig& config, Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count() * config.time_scale;
}

json twin_event(const json& event, const DaemonConfig& config, Clock::time_point start) {
  json e = event.is_object() ? event : json{{"value", event}};
  if (e.contains("t")) {
    json unix_time = e["t"];
    e["unix_time"] = std::move(unix_time);
  }
  e["t"] = cell_seconds(config, start);
  return e;
}

json cell_telemetry(const Cell& cell, const DaemonConfig& config, Clock::time_point start) {
  const auto robots = cell.robots();
  json list = json::array();
  for (std::size_t i = 0; i < robots.size(); ++i) {
    const auto& r = robots[i];
    list.push_back({{"name", config.stations[i].name},
                    {"y", r.y},
                    {"joints", r.joints},
                    {"state", std::string(protocol::to_string(r.state))},
                    {"link", r.link_up}});
  }
  return {{"t", cell_seconds(config, start)},
          {"step", cell.loop_steps()},
          {"mode", to_string(cell.mode())},
          {"robots", list}};
}

}  // namespace hbeam::daemon
