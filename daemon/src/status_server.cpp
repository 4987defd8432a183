#include "hbeam/daemon/status_server.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <deque>
#include <set>

#include "hbeam/daemon/cell.hpp"
#include "hbeam/daemon/line_framer.hpp"
#include "hbeam/daemon/server_guard.hpp"
#include "hbeam/sim/job.hpp"
#include "hbeam/sim/job_generator.hpp"

namespace hbeam::daemon {

namespace asio = boost::asio;
using asio::ip::tcp;
using nlohmann::json;

namespace {

class Session;

bool is_normal_close(const boost::system::error_code& ec) {
  return ec == asio::error::eof || ec == asio::error::operation_aborted || ec == asio::error::connection_reset ||
         ec == asio::error::broken_pipe;
}

json error_reply(const std::string& message) { return {{"ok", false}, {"error", message}}; }

std::string to_text(const json& j) { return j.dump(-1, ' ', false, json::error_handler_t::replace); }

// The "cmd" of a request line, empty when it has none (the reserve lane's filter).
std::string command_of(std::string_view line) {
  const json req = json::parse(is_valid_utf8(line) ? std::string(line) : repair_utf8(line), nullptr, false);
  if (!req.is_object()) return {};
  const auto it = req.find("cmd");
  return it != req.end() && it->is_string() ? it->get<std::string>() : std::string();
}

}  // namespace

struct StatusServer::Core : std::enable_shared_from_this<StatusServer::Core> {
  Core(asio::io_context& io, const tcp::endpoint& ep, Options o, LineHandler h)
      : acceptor(io, ep), options(o), handler(std::move(h)), reserve(o.reserve_clients) {}
  void admit(tcp::socket socket);
  AcceptLoop acceptor;
  Options options;
  LineHandler handler;
  std::set<std::shared_ptr<Session>> sessions;
  PeerCounts peers;
  ReservePool reserve;
  Counters counters;
  bool stopped = false;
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
        idle_timer_(socket_.get_executor()),
        line_timer_(socket_.get_executor()),
        write_timer_(socket_.get_executor()),
        core_(core),
        framer_(core->options.max_line),
        lane_(lane) {
    boost::system::error_code ec;
    const tcp::endpoint ep = socket_.remote_endpoint(ec);
    if (!ec) {
      address_ = ep.address();
      peer_ = ep.address().to_string() + ":" + std::to_string(ep.port());
    }
  }

  void start(std::uint64_t reserve_id = 0) {
    reserve_id_ = reserve_id;
    arm_idle();
    read();
  }

  void close() {
    if (closed_) return;
    closed_ = true;
    boost::system::error_code ignored;
    socket_.shutdown(tcp::socket::shutdown_both, ignored);
    socket_.close(ignored);
    idle_timer_.cancel();
    line_timer_.cancel();
    write_timer_.cancel();
    auto self = shared_from_this();  // the containers below may hold the last reference
    if (auto core = core_.lock()) {
      if (lane_ == Lane::kReserve) {
        if (!served_) ++core->counters.reserve_refused;
        core->reserve.remove(reserve_id_);
      } else if (core->sessions.erase(self) > 0) {
        core->peers.remove(address_);
      }
    }
  }

  [[nodiscard]] const asio::ip::address& address() const noexcept { return address_; }

 private:
  [[nodiscard]] bool reserve() const noexcept { return lane_ == Lane::kReserve; }

  // Normal lane: the idle deadline, restarted only by a request (never by stray bytes or empty lines).
  // Reserve lane: the connection's whole life.
  void arm_idle() {
    auto core = core_.lock();
    if (!core) return;
    idle_timer_.expires_after(reserve() ? core->options.reserve_timeout : core->options.idle_timeout);
    idle_timer_.async_wait([self = shared_from_this()](const boost::system::error_code& ec) {
      if (ec || self->closed_) return;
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
    if (!framer_.mid_line()) {
      if (line_armed_) line_timer_.cancel();
      line_armed_ = false;
      return;
    }
    if (line_armed_) return;
    line_armed_ = true;
    const std::uint64_t line = lines_;
    line_timer_.expires_after(core->options.line_timeout);
    line_timer_.async_wait([self = shared_from_this(), line](const boost::system::error_code& ec) {
      if (ec || self->closed_ || self->lines_ != line) return;
      self->line_armed_ = false;
      auto c = self->core_.lock();
      if (!c) return self->close();
      ++c->counters.line_timeouts;
      spdlog::warn("status client {}: line not finished within {} ms: closed", self->peer_,
                   c->options.line_timeout.count());
      self->finish(error_reply("line not finished within " + std::to_string(c->options.line_timeout.count()) +
                               " ms of its first byte"));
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
    while (!closed_ && !done_) {
      const LineFramer::Result r = framer_.next(data);
      if (r == LineFramer::Result::kNeedMore) break;
      ++lines_;
      if (r == LineFramer::Result::kTooLong) {
        refuse_line(error_reply("line too long (max " + std::to_string(framer_.max_line()) + " bytes)"));
        continue;
      }
      if (r == LineFramer::Result::kNulByte) {
        refuse_line(error_reply("line holds a NUL byte (at byte " + std::to_string(framer_.line().find('\0')) +
                                "): refused"));
        continue;
      }
      if (framer_.line().empty()) continue;  // not a request: the idle deadline keeps running
      admit(*core, framer_.line());
    }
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
    write_timer_.expires_after(core->options.write_timeout);
    write_timer_.async_wait([self = shared_from_this()](const boost::system::error_code& ec) {
      if (ec || self->closed_) return;
      spdlog::warn("status client {} write timed out: closed", self->peer_);
      self->close();
    });
    asio::async_write(socket_, asio::buffer(out_.front()),
                      [self = shared_from_this()](const boost::system::error_code& ec, std::size_t n) {
                        self->write_timer_.cancel();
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
  asio::steady_timer idle_timer_;
  asio::steady_timer line_timer_;
  asio::steady_timer write_timer_;
  std::weak_ptr<StatusServer::Core> core_;
  std::array<char, 4096> rx_{};
  LineFramer framer_;
  Lane lane_;
  std::uint64_t reserve_id_ = 0;
  std::deque<std::shared_ptr<Slot>> slots_;  // requests in line order, answered or not
  std::deque<std::string> out_;
  std::size_t queued_bytes_ = 0;
  std::uint64_t lines_ = 0;  // lines ended so far (tells the line deadline which line it was for)
  bool line_armed_ = false;
  bool reading_ = false;
  bool in_pump_ = false;
  bool done_ = false;       // no more lines will be read
  bool served_ = false;     // reserve lane: its line was served
  bool close_after_write_ = false;
  bool writing_ = false;
  bool closed_ = false;
};

}  // namespace

void StatusServer::Core::admit(tcp::socket socket) {
  boost::system::error_code ec;
  const auto ep = socket.remote_endpoint(ec);
  if (ec) return;  // already gone
  const ConnectionLimits limits{options.max_clients, options.max_clients_per_peer, options.reserve_clients};
  const Lane lane = choose_lane(limits, sessions.size(), peers.count(ep.address()), ep.address());
  auto s = std::make_shared<Session>(std::move(socket), shared_from_this(), lane);
  if (lane == Lane::kNormal) {
    sessions.insert(s);
    peers.add(s->address());
    return s->start();
  }
  const std::uint64_t id = reserve.add([s] { s->close(); });
  s->start(id);
}

StatusServer::StatusServer(asio::io_context& io, const tcp::endpoint& endpoint, Options options, LineHandler handler)
    : core_(std::make_shared<Core>(io, endpoint, options, std::move(handler))) {}

StatusServer::~StatusServer() { stop(); }

void StatusServer::start() {
  std::weak_ptr<Core> weak = core_;
  core_->acceptor.start([weak](tcp::socket socket) {
    if (auto core = weak.lock(); core && !core->stopped) core->admit(std::move(socket));
  });
}

void StatusServer::stop() {
  if (core_->stopped) return;
  core_->stopped = true;
  core_->acceptor.stop();
  auto sessions = core_->sessions;
  for (const auto& s : sessions) s->close();
  core_->sessions.clear();
  core_->reserve.close_all();
}

tcp::endpoint StatusServer::local_endpoint() const { return core_->acceptor.local_endpoint(); }
std::size_t StatusServer::clients() const noexcept { return core_->sessions.size(); }
std::uint64_t StatusServer::requests() const noexcept { return core_->counters.requests; }

StatusServer::Counters StatusServer::counters() const {
  Counters c = core_->counters;
  c.clients = core_->sessions.size();
  c.reserve_clients = core_->reserve.size();
  c.reserve_evicted = core_->reserve.evicted();
  c.accept_backoffs = core_->acceptor.backoffs();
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

// ---------------------------------------------------------------------------------------------------
// The control requests.

namespace {

json to_reply(const CommandReply& r) {
  if (!r.ok) return error_reply(r.error);
  return {{"ok", true}, {"result", r.result}};
}

// Commands that change the cell. All but estop need the token.
bool changes_cell(const std::string& cmd) {
  return cmd == "job.start" || cmd == "job.pause" || cmd == "job.resume" || cmd == "estop" || cmd == "reset";
}

bool token_matches(const std::string& expected, const json& request) {
  const auto it = request.find("token");
  if (it == request.end() || !it->is_string()) return false;
  const auto& got = it->get_ref<const std::string&>();
  if (got.size() != expected.size()) return false;
  unsigned char diff = 0;  // constant time in the token's length
  for (std::size_t i = 0; i < got.size(); ++i)
    diff = static_cast<unsigned char>(diff | (static_cast<unsigned char>(got[i]) ^ static_cast<unsigned char>(expected[i])));
  return diff == 0;
}

json start_job(Cell& cell, const json& req, const sim::CellParams& params) {
  const bool has_plates = req.contains("plates");
  const bool has_count = req.contains("count");
  if (has_plates == has_count) return error_reply("job.start needs either \"plates\" or \"count\" (with \"seed\")");
  if (has_plates) {
    const sim::JobParseResult parsed = sim::parse_jobs(json{{"plates", req["plates"]}}, params);
    if (!parsed.ok()) return error_reply("bad job: " + parsed.error);
    return to_reply(cell.start_job(parsed.jobs.front(), std::nullopt));
  }
  const json& count = req["count"];
  if (!count.is_number_unsigned() && !count.is_number_integer()) return error_reply("count: expected an integer");
  const auto n = count.get<std::int64_t>();
  if (n < 1 || n > params.max_plates) return error_reply("count: must be 1.." + std::to_string(params.max_plates));
  std::uint64_t seed = 1;
  if (req.contains("seed")) {
    const json& s = req["seed"];
    if (!s.is_number_unsigned() && !(s.is_number_integer() && s.get<std::int64_t>() >= 0))
      return error_reply("seed: expected a non-negative integer");
    seed = s.get<std::uint64_t>();
  }
  try {
    const sim::Job job = sim::generate_job(static_cast<std::size_t>(n), seed, params);
    return to_reply(cell.start_job(job, seed));
  } catch (const std::exception& e) {
    return error_reply(std::string("cannot generate the job: ") + e.what());
  }
}

// A stop button: anyone who reaches the port may press it, whatever else the request holds.
json emergency_stop(Cell& cell, const json& req, const std::string& peer) {
  const auto it = req.find("reason");
  const StopReason reason = sanitize_stop_reason(it == req.end() ? nullptr : &*it);
  if (!reason.problem.empty()) spdlog::warn("control: estop from {}: {}; recorded as '{}'", peer, reason.problem, reason.text);
  return to_reply(cell.estop("estop: " + reason.text));
}

// Parses limit and cursor; nullopt with error set on a bad value.
std::optional<HistoryQuery> history_query(const json& req, std::string& error) {
  HistoryQuery q;
  if (const auto it = req.find("limit"); it != req.end()) {
    if (!it->is_number_integer()) {
      error = "limit: expected an integer";
      return std::nullopt;
    }
    // Larger limits are capped, not refused: the reply says where the next page starts.
    q.limit = static_cast<int>(std::clamp<std::int64_t>(it->get<std::int64_t>(), 1, kMaxHistoryPage));
  }
  if (const auto it = req.find("cursor"); it != req.end() && !it->is_null()) {
    if (!it->is_number_integer() || it->get<std::int64_t>() < 1) {
      error = "cursor: expected a next_cursor from a previous reply (a positive integer)";
      return std::nullopt;
    }
    q.cursor = it->get<std::int64_t>();
  }
  return q;
}

json answer_control_request(Cell& cell, const std::string& token, const ControlHooks& hooks, const json& req,
                            const std::string& cmd, const std::string& peer) {
  try {
    if (cmd == "status") return {{"ok", true}, {"result", cell.status()}};
    if (cmd == "metrics") {
      json result = cell.metrics();
      if (hooks.metrics_extra && result.is_object()) {
        const json extra = hooks.metrics_extra();
        if (extra.is_object())
          for (const auto& [k, v] : extra.items()) result[k] = v;
      }
      return {{"ok", true}, {"result", std::move(result)}};
    }
    if (cmd == "estop") return emergency_stop(cell, req, peer);
    if (!changes_cell(cmd)) return error_reply("unknown command '" + cmd + "'");
    if (!token_matches(token, req)) return error_reply("missing or wrong token");
    if (cmd == "job.start") return start_job(cell, req, cell.params());
    if (cmd == "job.pause") return to_reply(cell.pause());
    if (cmd == "job.resume") return to_reply(cell.resume());
    return to_reply(cell.reset());
  } catch (const std::exception& e) {
    // Only a bug gets here (e.g. a JSON type error); the connection and the cell stay usable.
    return error_reply(std::string("internal error: ") + e.what());
  }
}

}  // namespace

void Reply::operator()(const json& reply) const { sink_(to_text(reply)); }

json history_reply(HistoryPage page) {
  if (!page.error.empty()) return error_reply("history: " + page.error);
  json result = json::object();
  result["jobs"] = std::move(page.jobs);
  if (page.next_cursor) result["next_cursor"] = *page.next_cursor;
  return {{"ok", true}, {"result", std::move(result)}};
}

void handle_control_line(Cell& cell, const std::string& token, const ControlHooks& hooks, std::string_view line,
                         const std::string& peer, const Reply& reply) {
  json req;
  if (is_valid_utf8(line)) {
    req = json::parse(line, nullptr, false);
  } else {
    // A stray byte (in a reason, say) must not turn a stop into "malformed JSON".
    spdlog::warn("control: request from {} is not valid UTF-8; bad bytes replaced by '?'", peer);
    req = json::parse(repair_utf8(line), nullptr, false);
  }
  if (req.is_discarded()) return reply(error_reply("malformed JSON"));
  if (!req.is_object()) return reply(error_reply("a request is a JSON object"));
  const auto cmd_it = req.find("cmd");
  if (cmd_it == req.end() || !cmd_it->is_string()) return reply(error_reply("missing \"cmd\""));
  const std::string cmd = cmd_it->get<std::string>();
  if (cmd == "history") {
    std::string error;
    const auto query = history_query(req, error);
    if (!query) return reply(error_reply(error));
    if (!hooks.history) return reply(error_reply("history: no record reader here"));
    return hooks.history(*query, reply);
  }
  json r = answer_control_request(cell, token, hooks, req, cmd, peer);
  if (changes_cell(cmd)) {
    if (r.value("ok", false))
      spdlog::info("control: {} from {}: ok", cmd, peer);
    else
      spdlog::warn("control: {} from {}: refused: {}", cmd, peer, r.value("error", std::string()));
  }
  reply(std::move(r));
}

json handle_control_request(Cell& cell, const std::string& token, std::string_view line, const std::string& peer) {
  json out;
  handle_control_line(cell, token, ControlHooks{}, line, peer,
                      Reply([&out](std::string text) { out = json::parse(text, nullptr, false); }));
  return out;
}

}  // namespace hbeam::daemon
