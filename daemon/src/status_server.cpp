#include "hbeam/daemon/status_server.hpp"

#include <spdlog/spdlog.h>

#include "hbeam/daemon/line_framer.hpp"

#include <deque>
#include <set>

#include "hbeam/daemon/cell.hpp"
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

}  // namespace

struct StatusServer::Core : std::enable_shared_from_this<StatusServer::Core> {
  Core(asio::io_context& io, const tcp::endpoint& ep, Options o, LineHandler h)
      : acceptor(io, ep), options(o), handler(std::move(h)) {}
  void accept();
  tcp::acceptor acceptor;
  Options options;
  LineHandler handler;
  std::set<std::shared_ptr<Session>> sessions;
  std::uint64_t requests = 0;
  bool stopped = false;
};

namespace {

std::string peer_of(const tcp::socket& socket) {
  boost::system::error_code ec;
  const tcp::endpoint ep = socket.remote_endpoint(ec);
  if (ec) return "unknown peer";
  return ep.address().to_string() + ":" + std::to_string(ep.port());
}

class Session : public std::enable_shared_from_this<Session> {
 public:
  Session(tcp::socket socket, std::shared_ptr<StatusServer::Core> core)
      : peer_(peer_of(socket)),
        socket_(std::move(socket)),
        idle_timer_(socket_.get_executor()),
        write_timer_(socket_.get_executor()),
        core_(core),
        framer_(core->options.max_line) {}

  void start() {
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
    write_timer_.cancel();
    if (auto core = core_.lock()) core->sessions.erase(shared_from_this());
  }

 private:
  void arm_idle() {
    auto core = core_.lock();
    if (!core) return;
    idle_timer_.expires_after(core->options.idle_timeout);
    idle_timer_.async_wait([self = shared_from_this()](const boost::system::error_code& ec) {
      if (ec || self->closed_) return;
      spdlog::debug("status client idle: closed");
      self->close();
    });
  }

  void read() {
    socket_.async_read_some(asio::buffer(rx_), [self = shared_from_this()](const boost::system::error_code& ec,
                                                                          std::size_t n) {
      if (self->closed_) return;
      if (ec) {
        if (!is_normal_close(ec)) spdlog::debug("status client read error: {}", ec.message());
        return self->close();
      }
      self->arm_idle();
      self->consume(std::string_view(self->rx_.data(), n));
      if (!self->closed_) self->read();
    });
  }

  void consume(std::string_view data) {
    auto core = core_.lock();
    if (!core) return close();
    while (!closed_) {
      const LineFramer::Result r = framer_.next(data);
      if (r == LineFramer::Result::kNeedMore) return;
      if (r == LineFramer::Result::kTooLong) {
        send(json{{"ok", false}, {"error", "line too long (max " + std::to_string(framer_.max_line()) + " bytes)"}});
        continue;
      }
      if (framer_.line().empty()) continue;
      ++core->requests;
      send(core->handler(framer_.line(), peer_));
    }
  }

  void send(const json& reply) {
    auto core = core_.lock();
    if (!core) return close();
    std::string text = reply.dump(-1, ' ', false, json::error_handler_t::replace);
    text.push_back('\n');
    queued_bytes_ += text.size();
    if (queued_bytes_ > core->options.max_output) {
      spdlog::warn("status client does not read its replies: closed");
      return close();
    }
    out_.push_back(std::move(text));
    if (!writing_) write();
  }

  void write() {
    auto core = core_.lock();
    if (!core || out_.empty()) return;
    writing_ = true;
    write_timer_.expires_after(core->options.write_timeout);
    write_timer_.async_wait([self = shared_from_this()](const boost::system::error_code& ec) {
      if (ec || self->closed_) return;
      spdlog::warn("status client write timed out: closed");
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
                        if (!self->out_.empty()) self->write();
                      });
  }

  std::string peer_;  // "address:port", for the control log
  tcp::socket socket_;
  asio::steady_timer idle_timer_;
  asio::steady_timer write_timer_;
  std::weak_ptr<StatusServer::Core> core_;
  std::array<char, 4096> rx_{};
  LineFramer framer_;
  std::deque<std::string> out_;
  std::size_t queued_bytes_ = 0;
  bool writing_ = false;
  bool closed_ = false;
};

}  // namespace

void StatusServer::Core::accept() {
  acceptor.async_accept([self = shared_from_this()](const boost::system::error_code& ec, tcp::socket socket) {
    if (self->stopped) return;
    if (!ec) {
      if (self->sessions.size() >= self->options.max_clients) {
        boost::system::error_code ignored;
        socket.close(ignored);
      } else {
        auto s = std::make_shared<Session>(std::move(socket), self);
        self->sessions.insert(s);
        s->start();
      }
    } else if (ec == asio::error::operation_aborted) {
      return;
    }
    self->accept();
  });
}

StatusServer::StatusServer(asio::io_context& io, const tcp::endpoint& endpoint, Options options, LineHandler handler)
    : core_(std::make_shared<Core>(io, endpoint, options, std::move(handler))) {}

StatusServer::~StatusServer() { stop(); }

void StatusServer::start() { core_->accept(); }

void StatusServer::stop() {
  if (core_->stopped) return;
  core_->stopped = true;
  boost::system::error_code ignored;
  core_->acceptor.close(ignored);
  auto sessions = core_->sessions;
  for (const auto& s : sessions) s->close();
  core_->sessions.clear();
}

tcp::endpoint StatusServer::local_endpoint() const { return core_->acceptor.local_endpoint(); }
std::size_t StatusServer::clients() const noexcept { return core_->sessions.size(); }
std::uint64_t StatusServer::requests() const noexcept { return core_->requests; }

namespace {

json error_reply(const std::string& message) { return {{"ok", false}, {"error", message}}; }

json to_reply(const CommandReply& r) {
  if (!r.ok) return error_reply(r.error);
  return {{"ok", true}, {"result", r.result}};
}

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

json answer_control_request(Cell& cell, const std::string& token, const json& req, const std::string& cmd) {
  try {
    if (cmd == "status") return {{"ok", true}, {"result", cell.status()}};
    if (cmd == "metrics") return {{"ok", true}, {"result", cell.metrics()}};
    if (cmd == "history") {
      int limit = 20;
      if (const auto it = req.find("limit"); it != req.end()) {
        if (!it->is_number_integer()) return error_reply("limit: expected an integer");
        limit = std::clamp(it->get<int>(), 1, 1000);
      }
      return {{"ok", true}, {"result", {{"jobs", cell.history(limit)}}}};
    }
    if (!changes_cell(cmd)) return error_reply("unknown command '" + cmd + "'");
    if (!token_matches(token, req)) return error_reply("missing or wrong token");
    if (cmd == "job.start") return start_job(cell, req, cell.params());
    if (cmd == "job.pause") return to_reply(cell.pause());
    if (cmd == "job.resume") return to_reply(cell.resume());
    if (cmd == "estop") {
      std::string reason = "estop requested by a control client";
      if (const auto it = req.find("reason"); it != req.end()) {
        if (!it->is_string() || it->get_ref<const std::string&>().size() > 200)
          return error_reply("reason: expected a string of at most 200 characters");
        if (!it->get_ref<const std::string&>().empty()) reason = "estop: " + it->get<std::string>();
      }
      return to_reply(cell.estop(reason));
    }
    return to_reply(cell.reset());
  } catch (const std::exception& e) {
    // Only a bug gets here (e.g. a JSON type error); the connection and the cell stay usable.
    return error_reply(std::string("internal error: ") + e.what());
  }
}

}  // namespace

json handle_control_request(Cell& cell, const std::string& token, std::string_view line, const std::string& peer) {
  const json req = json::parse(line, nullptr, false);
  if (req.is_discarded()) return error_reply("malformed JSON");
  if (!req.is_object()) return error_reply("a request is a JSON object");
  const auto cmd_it = req.find("cmd");
  if (cmd_it == req.end() || !cmd_it->is_string()) return error_reply("missing \"cmd\"");
  const std::string& cmd = cmd_it->get_ref<const std::string&>();
  json reply = answer_control_request(cell, token, req, cmd);
  if (changes_cell(cmd)) {
    if (reply.value("ok", false))
      spdlog::info("control: {} from {}: ok", cmd, peer);
    else
      spdlog::warn("control: {} from {}: refused: {}", cmd, peer, reply.value("error", std::string()));
  }
  return reply;
}

}  // namespace hbeam::daemon
