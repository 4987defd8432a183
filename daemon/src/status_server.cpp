#include "hbeam/daemon/status_server.hpp"

#include <spdlog/spdlog.h>

#include <deque>

#include "hbeam/daemon/control_protocol.hpp"
#include "hbeam/daemon/line_framer.hpp"
#include "hbeam/daemon/stream_server.hpp"

namespace hbeam::daemon {

namespace asio = boost::asio;
using asio::ip::tcp;
using nlohmann::json;

namespace {

class Session;

json error_reply(const std::string& message) { return {{"ok", false}, {"error", message}}; }

std::string to_text(const json& j) { return j.dump(-1, ' ', false, json::error_handler_t::replace); }

// The "cmd" of a request line, empty when it has none (the reserve lane's filter).
std::string command_of(std::string_view line) { return parse_control_request(line).cmd; }

}  // namespace

struct StatusServer::Core : std::enable_shared_from_this<StatusServer::Core> {
  Core(asio::io_context& io, const tcp::endpoint& ep, Options o, LineHandler h)
      : server(io, ep, {{o.max_clients, o.max_clients_per_peer, o.reserve_clients}}),
        options(o),
        handler(std::move(h)) {}
  void admit(tcp::socket socket, Lane lane);
  StreamServer<Session> server;
  Options options;
  LineHandler handler;
  Counters counters;
};

namespace {

// Requests queued on one connection at most (being answered, or answered and waiting for an earlier one).
constexpr std::size_t kMaxQueued = 8;

// One request line and its reply; replies leave in the order of their lines.
struct Slot {
  std::string text;  // the reply, once done
  bool done = false;
};

class Session : public std::enable_shared_from_this<Session> {
 public:
  Session(tcp::socket socket, const std::shared_ptr<StatusServer::Core>& core, Lane lane)
      : socket_(std::move(socket)),
        idle_deadline_(socket_.get_executor()),
        write_deadline_(socket_.get_executor()),
        core_(core),
        reader_(socket_.get_executor(), core->options.max_line),
        lane_(lane) {
    boost::system::error_code ec;
    const tcp::endpoint ep = socket_.remote_endpoint(ec);
    if (!ec) {
      address_ = ep.address();
      peer_ = ep.address().to_string() + ":" + std::to_string(ep.port());
    }
  }

  void start(std::uint64_t id) {
    id_ = id;
    arm_idle();
    read();
  }

  void close() {
    if (closed_) return;
    closed_ = true;
    close_socket(socket_);
    idle_deadline_.cancel();
    reader_.cancel_deadline();
    write_deadline_.cancel();
    auto self = shared_from_this();  // the server may hold the last reference
    if (auto core = core_.lock()) core->server.forget(lane_, id_, served_);
  }

  [[nodiscard]] const asio::ip::address& address() const noexcept { return address_; }

 private:
  [[nodiscard]] bool reserve() const noexcept { return lane_ == Lane::kReserve; }

  // Normal lane: the idle deadline, restarted only by a request (never by stray bytes or empty lines).
  // Reserve lane: the connection's whole life.
  void arm_idle() {
    auto core = core_.lock();
    if (!core) return;
    const auto after = reserve() ? core->options.reserve_timeout : core->options.idle_timeout;
    idle_deadline_.arm(after, [self = shared_from_this()] {
      if (self->closed_) return;
      auto c = self->core_.lock();
      if (!c) return self->close();
      if (self->reserve()) {
        if (self->done_ || !self->slots_.empty()) return self->close();
        return self->finish(error_reply("too many status clients (max " + std::to_string(c->options.max_clients) +
                                        "): this connection may send one estop or status line, at once"));
      }
      ++c->counters.idle_timeouts;
      spdlog::debug("status client {} idle: closed", self->peer_);
      self->close();
    });
  }

  // The line deadline runs from a line's first byte to its end; trickling bytes cannot extend it.
  void update_line_deadline() {
    auto core = core_.lock();
    if (!core || closed_ || reserve()) return;
    reader_.update_deadline(core->options.line_timeout, [self = shared_from_this()] {
      if (self->closed_) return;
      auto c = self->core_.lock();
      if (!c) return self->close();
      ++c->counters.line_timeouts;
      spdlog::warn("status client {}: line not finished within {} ms: closed", self->peer_,
                   c->options.line_timeout.count());
      self->finish(error_reply(line_timeout_refusal(c->options.line_timeout)));
    });
  }

  void read() {
    // A client that pipelines more requests than kMaxQueued behind a slow one waits: memory stays bounded.
    if (closed_ || reading_ || done_ || slots_.size() >= kMaxQueued) return;
    reading_ = true;
    socket_.async_read_some(asio::buffer(rx_), [self = shared_from_this()](const boost::system::error_code& ec,
                                                                          std::size_t n) {
      self->reading_ = false;
      if (self->closed_) return;
      if (ec) {
        if (!is_normal_close(ec)) spdlog::debug("status client read error: {}", ec.message());
        return self->close();
      }
      self->consume(std::string_view(self->rx_.data(), n));
      self->read();
    });
  }

  // Frames lines and answers them in order.
  void consume(std::string_view data) {
    auto core = core_.lock();
    if (!core) return close();
    // An empty line is not a request: the idle deadline keeps running.
    reader_.consume(
        data, [this] { return !closed_ && !done_; }, [this, &core](const std::string& line) { admit(*core, line); },
        [this](const std::string& error) { refuse_line(error_reply(error)); });
    pump();
    update_line_deadline();
  }

  void admit(StatusServer::Core& core, const std::string& line) {
    if (reserve()) {
      const std::string cmd = command_of(line);
      if (cmd != "estop" && cmd != "status")
        return finish(error_reply("too many status clients (max " + std::to_string(core.options.max_clients) +
                                  "): only estop and status are served on this connection"));
      served_ = true;
      ++core.counters.reserve_served;
      done_ = true;  // one line, then close
    } else {
      arm_idle();
    }
    ++core.counters.requests;
    auto slot = std::make_shared<Slot>();
    slots_.push_back(slot);
    // Carried out as read, in line order; only the replies wait for those before them. So a stop never
    // waits behind a request still being answered (a history page on the reader's thread).
    dispatch(core, slot, line);
  }

  // A line that is not a request: an error reply; the reserve lane's one line is then used up.
  void refuse_line(const json& reply) {
    if (reserve()) return finish(reply);
    push_answered(reply);
  }

  void push_answered(const json& reply) {
    auto slot = std::make_shared<Slot>();
    slot->done = true;
    slot->text = to_text(reply);
    slots_.push_back(std::move(slot));
  }

  void dispatch(StatusServer::Core& core, const std::shared_ptr<Slot>& slot, const std::string& line) {
    std::weak_ptr<Session> weak = weak_from_this();
    std::weak_ptr<Slot> weak_slot = slot;
    core.handler(line, peer_, Reply([weak, weak_slot](std::string text) {
      auto self = weak.lock();
      auto s = weak_slot.lock();
      if (!self || !s || s->done || self->closed_) return;
      s->done = true;
      s->text = std::move(text);
      self->pump();
      self->read();  // the queue may have room again
    }));
  }

  // Sends the replies that are ready, in the order of their lines.
  void pump() {
    if (in_pump_) return;
    auto core = core_.lock();
    if (!core) return close();
    in_pump_ = true;
    while (!closed_ && !slots_.empty()) {
      const std::shared_ptr<Slot> front = slots_.front();
      if (!front->done) break;  // answered later: its reply comes back through pump()
      respond_text(std::move(front->text));
      slots_.pop_front();
    }
    in_pump_ = false;
    if (done_ && slots_.empty() && !closed_) {
      close_after_write_ = true;  // the last reply is queued: close once it is written
      if (!writing_) write();
    }
  }

  // The last reply of this connection (after those still due): written, then the connection closes.
  void finish(const json& reply) {
    done_ = true;
    push_answered(reply);
    pump();
  }

  void respond(const json& reply) { respond_text(to_text(reply)); }

  void respond_text(std::string text) {
    auto core = core_.lock();
    if (!core) return close();
    text.push_back('\n');
    queued_bytes_ += text.size();
    if (queued_bytes_ > core->options.max_output) {
      spdlog::warn("status client {} does not read its replies: closed", peer_);
      return close();
    }
    out_.push_back(std::move(text));
    if (!writing_) write();
  }

  void write() {
    auto core = core_.lock();
    if (!core || closed_) return;
    if (out_.empty()) {
      if (close_after_write_) close();
      return;
    }
    writing_ = true;
    write_deadline_.arm(core->options.write_timeout, [self = shared_from_this()] {
      if (self->closed_) return;
      spdlog::warn("status client {} write timed out: closed", self->peer_);
      self->close();
    });
    asio::async_write(socket_, asio::buffer(out_.front()),
                      [self = shared_from_this()](const boost::system::error_code& ec, std::size_t n) {
                        self->write_deadline_.cancel();
                        self->writing_ = false;
                        if (self->closed_) return;
                        if (ec) return self->close();
                        self->queued_bytes_ -= n;
                        self->out_.pop_front();
                        self->write();
                      });
  }

  std::string peer_ = "unknown peer";  // "address:port", for the control log
  asio::ip::address address_;
  tcp::socket socket_;
  Deadline idle_deadline_;  // normal lane: no request this long; reserve lane: the whole life
  Deadline write_deadline_;
  std::weak_ptr<StatusServer::Core> core_;
  std::array<char, 4096> rx_{};
  LineReader reader_;
  Lane lane_;
  std::uint64_t id_ = 0;  // in core's server, on lane_
  std::deque<std::shared_ptr<Slot>> slots_;  // requests in line order, answered or not
  std::deque<std::string> out_;
  std::size_t queued_bytes_ = 0;
  bool reading_ = false;
  bool in_pump_ = false;
  bool done_ = false;       // no more lines will be read
  bool served_ = false;     // reserve lane: its line was served
  bool close_after_write_ = false;
  bool writing_ = false;
  bool closed_ = false;
};

}  // namespace

void StatusServer::Core::admit(tcp::socket socket, Lane lane) {
  auto s = std::make_shared<Session>(std::move(socket), shared_from_this(), lane);
  s->start(server.add(lane, s, s->address()));
}

StatusServer::StatusServer(asio::io_context& io, const tcp::endpoint& endpoint, Options options, LineHandler handler)
    : core_(std::make_shared<Core>(io, endpoint, options, std::move(handler))) {}

StatusServer::~StatusServer() { stop(); }

void StatusServer::start() {
  std::weak_ptr<Core> weak = core_;
  core_->server.start([weak](tcp::socket socket, Lane lane) {
    if (auto core = weak.lock()) core->admit(std::move(socket), lane);
  });
}

void StatusServer::stop() { core_->server.stop(); }

tcp::endpoint StatusServer::local_endpoint() const { return core_->server.local_endpoint(); }
std::size_t StatusServer::clients() const noexcept { return core_->server.size(); }
std::uint64_t StatusServer::requests() const noexcept { return core_->counters.requests; }

StatusServer::Counters StatusServer::counters() const {
  Counters c = core_->counters;
  c.clients = core_->server.size();
  c.reserve_clients = core_->server.reserve_size();
  c.reserve_evicted = core_->server.reserve_evicted();
  c.reserve_refused = core_->server.reserve_refused();
  c.accept_backoffs = core_->server.accept_backoffs();
  return c;
}

json StatusServer::metrics() const {
  const Counters c = counters();
  return {{"clients", c.clients},
          {"reserve_clients", c.reserve_clients},
          {"requests", c.requests},
          {"reserve_served", c.reserve_served},
          {"reserve_refused", c.reserve_refused},
          {"reserve_evicted", c.reserve_evicted},
          {"line_timeouts", c.line_timeouts},
          {"idle_timeouts", c.idle_timeouts},
          {"accept_backoffs", c.accept_backoffs}};
}

void Reply::operator()(const json& reply) const { sink_(to_text(reply)); }

}  // namespace hbeam::daemon
