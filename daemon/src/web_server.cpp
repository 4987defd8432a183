#include "hbeam/daemon/web_server.hpp"

#include "hbeam/daemon/detail/beast.hpp"  // right after the Asio headers: see there

#include <spdlog/spdlog.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <set>
#include <stdexcept>

#include "hbeam/daemon/outbound_queue.hpp"
#include "hbeam/daemon/prometheus.hpp"
#include "hbeam/daemon/stream_server.hpp"
#include "hbeam/daemon/telemetry_ticker.hpp"

namespace hbeam::daemon {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace fs = std::filesystem;
using asio::ip::tcp;
using nlohmann::json;
using Message = OutboundQueue::Message;

namespace {

constexpr std::string_view kServerName = "hbeamd";
constexpr std::string_view kHtmlPolicy =
    "default-src 'self'; connect-src 'self' ws: wss:; img-src 'self' data:; frame-ancestors 'none'";

// is_normal_close, and Beast's own ways of saying the same (a deadline of ours included).
bool is_normal_web_close(const boost::system::error_code& ec) {
  return is_normal_close(ec) || ec == http::error::end_of_stream || ec == websocket::error::closed ||
         ec == beast::error::timeout;
}

std::string lower(std::string_view s) {
  std::string out(s);
  for (auto& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

Message make_message(std::string text) { return std::make_shared<const std::string>(std::move(text)); }

std::string error_json(const std::string& message) {
  return json{{"type", "error"}, {"error", message}}.dump(-1, ' ', false, json::error_handler_t::replace);
}

}  // namespace

// ---------------------------------------------------------------------------------------------------
// Free helpers.

std::optional<std::string_view> top_level_type(std::string_view s) noexcept {
  const std::size_t n = s.size();
  auto skip_ws = [&](std::size_t i) {
    while (i < n && (s[i] == ' ' || s[i] == '\t' || s[i] == '\n' || s[i] == '\r')) ++i;
    return i;
  };
  std::size_t i = skip_ws(0);
  if (i >= n || s[i] != '{') return std::nullopt;
  int depth = 0;
  bool in_string = false;
  bool escaped = false;
  bool expect_key = false;
  for (; i < n; ++i) {
    const char c = s[i];
    if (in_string) {
      if (escaped) {
        escaped = false;
      } else if (c == '\\') {
        escaped = true;
      } else if (c == '"') {
        in_string = false;
      }
      continue;
    }
    switch (c) {
      case '{':
      case '[':
        ++depth;
        if (depth == 1) expect_key = true;
        break;
      case '}':
      case ']':
        --depth;
        if (depth <= 0) return std::nullopt;
        break;
      case ',':
        if (depth == 1) expect_key = true;
        break;
      case '"': {
        if (depth != 1 || !expect_key) {
          in_string = true;
          break;
        }
        expect_key = false;
        std::size_t j = i + 1;
        const std::size_t key_start = j;
        while (j < n && s[j] != '"') j += s[j] == '\\' ? 2U : 1U;
        if (j >= n) return std::nullopt;
        const std::string_view key = s.substr(key_start, j - key_start);
        j = skip_ws(j + 1);
        if (j >= n || s[j] != ':') return std::nullopt;
        j = skip_ws(j + 1);
        if (key == "type") {
          if (j >= n || s[j] != '"') return std::nullopt;
          const std::size_t v_start = j + 1;
          std::size_t k = v_start;
          while (k < n && s[k] != '"') {
            if (s[k] == '\\') return std::nullopt;  // the stream's types never need escapes
            ++k;
          }
          if (k >= n) return std::nullopt;
          return s.substr(v_start, k - v_start);
        }
        i = j - 1;  // the loop's ++i lands on the value
        break;
      }
      default: break;
    }
  }
  return std::nullopt;
}

std::string_view content_type_for(std::string_view filename) noexcept {
  const auto dot = filename.rfind('.');
  if (dot == std::string_view::npos) return "application/octet-stream";
  std::array<char, 8> ext{};
  const std::string_view e = filename.substr(dot + 1);
  if (e.size() > ext.size()) return "application/octet-stream";
  for (std::size_t i = 0; i < e.size(); ++i)
    ext[i] = static_cast<char>(std::tolower(static_cast<unsigned char>(e[i])));
  const std::string_view x(ext.data(), e.size());
  if (x == "html" || x == "htm") return "text/html; charset=utf-8";
  if (x == "js" || x == "mjs") return "text/javascript; charset=utf-8";
  if (x == "css") return "text/css; charset=utf-8";
  if (x == "json" || x == "map") return "application/json";
  if (x == "txt") return "text/plain; charset=utf-8";
  if (x == "svg") return "image/svg+xml";
  if (x == "png") return "image/png";
  if (x == "jpg" || x == "jpeg") return "image/jpeg";
  if (x == "gif") return "image/gif";
  if (x == "ico") return "image/x-icon";
  if (x == "webp") return "image/webp";
  if (x == "woff2") return "font/woff2";
  if (x == "woff") return "font/woff";
  if (x == "wasm") return "application/wasm";
  return "application/octet-stream";
}

namespace {

// A host name as compared: lower case, no trailing dot.
std::string normal_name(std::string_view name) {
  std::string n = lower(name);
  if (!n.empty() && n.back() == '.') n.pop_back();
  return n;
}

// Splits "name[:port]" or "[v6][:port]"; false when malformed.
bool split_host(std::string_view host, std::string& name, std::optional<std::uint16_t>& port) {
  std::string_view rest;
  if (!host.empty() && host.front() == '[') {
    const auto close = host.find(']');
    if (close == std::string_view::npos) return false;
    name = std::string(host.substr(1, close - 1));
    rest = host.substr(close + 1);
    if (!rest.empty() && rest.front() != ':') return false;
  } else {
    const auto colon = host.rfind(':');
    if (colon != std::string_view::npos && host.find(':') != colon) return false;  // bare IPv6: malformed
    name = std::string(host.substr(0, colon));
    if (colon != std::string_view::npos) rest = host.substr(colon);
  }
  if (!rest.empty()) {
    rest.remove_prefix(1);
    if (rest.empty() || rest.size() > 5) return false;
    unsigned v = 0;
    for (const char c : rest) {
      if (c < '0' || c > '9') return false;
      v = v * 10U + static_cast<unsigned>(c - '0');
    }
    if (v > 65535U) return false;
    port = static_cast<std::uint16_t>(v);
  }
  return !name.empty();
}

}  // namespace

bool host_allowed(std::string_view host, const tcp::endpoint& bound, const std::vector<std::string>& names) {
  while (!host.empty() && (host.back() == ' ' || host.back() == '\t')) host.remove_suffix(1);
  while (!host.empty() && (host.front() == ' ' || host.front() == '\t')) host.remove_prefix(1);
  std::string name;
  std::optional<std::uint16_t> port;
  if (!split_host(host, name, port)) return false;
  name = normal_name(name);
  const std::uint16_t effective_port = port.value_or(80);
  for (const auto& entry : names) {  // configured names: "name" (bound port) or "name:port"
    std::string ename;
    std::optional<std::uint16_t> eport;
    if (!split_host(entry, ename, eport)) continue;
    if (normal_name(ename) == name && effective_port == eport.value_or(bound.port())) return true;
  }
  if (effective_port != bound.port()) return false;
  const auto& a = bound.address();
  boost::system::error_code ec;
  const auto literal = asio::ip::make_address(name, ec);
  if (!ec) {
    // An IP literal cannot be rebound by DNS: on a wildcard bind any is fine, else ours (or loopback on loopback).
    if (a.is_unspecified()) return true;
    return literal == a || (a.is_loopback() && literal.is_loopback());
  }
  return name == "localhost" && (a.is_loopback() || a.is_unspecified());
}

namespace {

int hex_value(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

std::optional<std::string> percent_decode(std::string_view s) {
  std::string out;
  out.reserve(s.size());
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s[i] != '%') {
      out.push_back(s[i]);
      continue;
    }
    if (i + 2 >= s.size()) return std::nullopt;
    const int hi = hex_value(s[i + 1]);
    const int lo = hex_value(s[i + 2]);
    if (hi < 0 || lo < 0) return std::nullopt;
    out.push_back(static_cast<char>(hi * 16 + lo));
    i += 2;
  }
  return out;
}

// True when p is root or below it (both canonical).
bool is_within(const fs::path& root, const fs::path& p) {
  auto r = root.begin();
  auto q = p.begin();
  for (; r != root.end(); ++r, ++q) {
    if (q == p.end() || *r != *q) return false;
  }
  return true;
}

}  // namespace

std::optional<fs::path> resolve_static_path(const fs::path& root, std::string_view target) {
  if (root.empty()) return std::nullopt;
  target = target.substr(0, std::min(target.find('?'), target.find('#')));
  if (target.empty() || target.front() != '/') return std::nullopt;
  const auto decoded = percent_decode(target);
  if (!decoded) return std::nullopt;
  if (decoded->find('\0') != std::string::npos || decoded->find('\\') != std::string::npos) return std::nullopt;
  fs::path rel;
  std::string_view rest(*decoded);
  bool trailing_slash = rest.back() == '/';
  while (!rest.empty()) {
    const auto slash = rest.find('/');
    const std::string_view seg = rest.substr(0, slash);
    rest = slash == std::string_view::npos ? std::string_view{} : rest.substr(slash + 1);
    if (seg.empty() || seg == ".") continue;
    if (seg == "..") return std::nullopt;
    rel /= fs::path(std::string(seg));
  }
  if (rel.empty() || trailing_slash) rel /= "index.html";
  std::error_code ec;
  const fs::path root_canon = fs::canonical(root, ec);
  if (ec) return std::nullopt;
  fs::path full = fs::weakly_canonical(root_canon / rel, ec);
  if (ec || !is_within(root_canon, full)) return std::nullopt;
  if (fs::is_directory(full, ec)) {
    full = fs::weakly_canonical(full / "index.html", ec);
    if (ec || !is_within(root_canon, full)) return std::nullopt;
  }
  return full;
}

// ---------------------------------------------------------------------------------------------------
// The server's shared state.

namespace {

// Anything the server must be able to close at stop().
class Connection {
 public:
  virtual ~Connection() = default;
  virtual void close() = 0;
};

class WsSession;

}  // namespace

struct WebServer::Core : std::enable_shared_from_this<WebServer::Core> {
  Core(asio::io_context& io, const tcp::endpoint& ep, Options o, Callbacks c)
      : server(io, ep,
               {{o.max_connections, o.max_connections_per_peer, o.reserve_connections}, true, o.send_buffer_bytes}),
        options(std::move(o)),
        callbacks(std::move(c)) {}
  void admit(tcp::socket socket, Lane lane);
  void publish_telemetry(json body);
  void fan_out(const Message& m, bool telemetry);

  // Connections (HTTP and WebSocket) and their addresses; beyond the limits, the reserve lane: one
  // request each, only /healthz.
  StreamServer<Connection> server;
  std::unique_ptr<TelemetryTicker> ticker;  // only with Options::telemetry_period and Callbacks::telemetry
  Options options;
  Callbacks callbacks;
  fs::path root;  // canonical web root, empty when none
  tcp::endpoint bound;  // the bound address and real port: what a Host header must name
  std::set<std::shared_ptr<WsSession>> sessions;  // handshaken WebSocket clients
  Counters counters;
  std::uint64_t telemetry_seq = 0;
};

namespace {

std::string peer_of(const tcp::socket& s) {
  boost::system::error_code ec;
  const auto ep = s.remote_endpoint(ec);
  return ec ? std::string("?") : ep.address().to_string() + ":" + std::to_string(ep.port());
}

// ---------------------------------------------------------------------------------------------------
// One WebSocket client: read-only stream of the published messages.

class WsSession : public Connection, public std::enable_shared_from_this<WsSession> {
 public:
  WsSession(beast::tcp_stream stream, std::shared_ptr<WebServer::Core> core, std::string peer)
      : ws_(std::move(stream)),
        write_deadline_(ws_.get_executor()),
        core_(core),
        peer_(std::move(peer)),
        queue_(core->options.max_queued_events) {}

  // Takes over connection id (its HTTP connection's) and answers the upgrade request.
  void run(http::request<http::string_body> req, std::uint64_t id) {
    auto core = core_.lock();
    if (!core) return;
    id_ = id;
    core->server.replace(id_, shared_from_this());
    req_ = std::move(req);
    beast::get_lowest_layer(ws_).expires_never();  // the websocket stream's own timeouts take over
    websocket::stream_base::timeout t{};
    t.handshake_timeout = core->options.read_timeout;
    t.idle_timeout = core->options.idle_timeout;
    t.keep_alive_pings = true;
    ws_.set_option(t);
    ws_.set_option(websocket::stream_base::decorator(
        [](websocket::response_type& res) { res.set(http::field::server, kServerName); }));
    ws_.read_message_max(core->options.max_message);
    ws_.text(true);
    ws_.async_accept(req_, [self = shared_from_this()](const boost::system::error_code& ec) { self->on_accept(ec); });
  }

  void close() override {
    if (closed_) return;
    closed_ = true;
    close_socket(beast::get_lowest_layer(ws_).socket());
    write_deadline_.cancel();
    queue_.clear();
    auto self = shared_from_this();  // the server may hold the last reference
    if (auto core = core_.lock()) {
      core->sessions.erase(self);
      core->server.forget(Lane::kNormal, id_);
    }
  }

  void push(const Message& m, bool telemetry) {
    if (closed_) return;
    auto core = core_.lock();
    if (!core) return;
    if (telemetry ? queue_.push_telemetry(m) : queue_.push_event(m)) {
      ++(telemetry ? core->counters.telemetry_dropped : core->counters.events_dropped);
      ++core->counters.dropped;
    }
    core->counters.max_queued = std::max(core->counters.max_queued, queue_.size());
    if (!writing_) write();
  }

 private:
  void on_accept(const boost::system::error_code& ec) {
    auto core = core_.lock();
    if (!core || closed_) return;
    if (ec) {
      if (!is_normal_web_close(ec)) spdlog::debug("web client {}: WebSocket handshake failed: {}", peer_, ec.message());
      return close();
    }
    req_ = {};
    ++core->counters.ws_accepted;
    core->sessions.insert(shared_from_this());
    read();
  }

  void read() {
    ws_.async_read(rx_, [self = shared_from_this()](const boost::system::error_code& ec, std::size_t) {
      if (self->closed_) return;
      if (ec) {
        if (!is_normal_web_close(ec)) spdlog::debug("web client {}: {}", self->peer_, ec.message());
        return self->close();
      }
      self->rx_.consume(self->rx_.size());
      if (auto core = self->core_.lock()) {
        ++core->counters.client_messages;
        // Read-only: the page cannot change the cell. Answered, never acted upon.
        self->push(make_message(error_json("read-only stream: client messages are ignored")), false);
      }
      if (!self->closed_) self->read();
    });
  }

  void write() {
    auto core = core_.lock();
    if (!core || closed_) return;
    current_ = queue_.pop_event();
    if (!current_) current_ = queue_.take_telemetry();
    if (!current_) return;
    writing_ = true;
    write_deadline_.arm(core->options.write_timeout, [self = shared_from_this()] {
      if (self->closed_) return;
      if (auto c = self->core_.lock()) ++c->counters.closed_slow;
      spdlog::warn("web client {} does not read: closed by the write deadline", self->peer_);
      self->close();
    });
    ws_.async_write(asio::buffer(*current_), [self = shared_from_this()](const boost::system::error_code& ec,
                                                                         std::size_t) {
      self->write_deadline_.cancel();
      self->writing_ = false;
      self->current_.reset();
      if (self->closed_) return;
      if (ec) {
        if (!is_normal_web_close(ec)) spdlog::debug("web client {} write error: {}", self->peer_, ec.message());
        return self->close();
      }
      if (auto c = self->core_.lock()) ++c->counters.sent;
      self->write();
    });
  }

  websocket::stream<beast::tcp_stream> ws_;
  Deadline write_deadline_;
  std::weak_ptr<WebServer::Core> core_;
  std::string peer_;
  std::uint64_t id_ = 0;  // the HTTP connection's, taken over
  http::request<http::string_body> req_;
  beast::flat_buffer rx_;
  OutboundQueue queue_;         // the slow-client rule
  Message current_;             // being written
  bool writing_ = false;
  bool closed_ = false;
};

// ---------------------------------------------------------------------------------------------------
// One HTTP connection: requests one at a time (keep-alive), or an upgrade to WsSession.

class HttpSession : public Connection, public std::enable_shared_from_this<HttpSession> {
 public:
  HttpSession(tcp::socket socket, std::shared_ptr<WebServer::Core> core, Lane lane)
      : peer_(peer_of(socket)), stream_(std::move(socket)), core_(std::move(core)), lane_(lane) {
    boost::system::error_code ec;
    const auto ep = stream_.socket().remote_endpoint(ec);
    if (!ec) address_ = ep.address();
  }

  // Reserve lane: not counted as a connection; one request within reserve_timeout, only /healthz.
  void start(std::uint64_t id) {
    id_ = id;
    read();
  }

  void close() override {
    if (closed_) return;
    closed_ = true;
    close_socket(stream_.socket());
    auto self = shared_from_this();  // the server may hold the last reference
    if (auto core = core_.lock()) core->server.forget(lane_, id_, served_);
  }

  [[nodiscard]] const asio::ip::address& address() const noexcept { return address_; }

 private:
  void read() {
    auto core = core_.lock();
    if (!core || closed_) return;
    parser_.emplace();
    parser_->header_limit(static_cast<std::uint32_t>(std::min<std::size_t>(core->options.max_header, 0xFFFFFFFFU)));
    parser_->body_limit(core->options.max_message);
    // The whole request within the deadline, however slowly it trickles in.
    stream_.expires_after(lane_ == Lane::kReserve ? core->options.reserve_timeout : core->options.read_timeout);
    http::async_read(stream_, buffer_, *parser_,
                     [self = shared_from_this()](const boost::system::error_code& ec, std::size_t) {
                       self->on_read(ec);
                     });
  }

  void on_read(const boost::system::error_code& ec) {
    if (closed_) return;
    auto core = core_.lock();
    if (!core) return close();
    if (ec) {
      if (is_normal_web_close(ec)) return close();
      // Not HTTP, or over a limit: say so once, then close.
      if (ec == http::error::header_limit) return reply_error(http::status::request_header_fields_too_large,
                                                              "request header too large", false, nullptr);
      if (ec == http::error::body_limit)
        return reply_error(http::status::payload_too_large, "request body too large", false, nullptr);
      return reply_error(http::status::bad_request, "bad request: " + ec.message(), false, nullptr);
    }
    http::request<http::string_body> req = parser_->release();
    handle(*core, std::move(req));
  }

  bool origin_allowed(const WebServer::Core& core, const http::request<http::string_body>& req) const {
    const auto it = req.find(http::field::origin);
    if (it == req.end()) return core.options.allow_missing_origin;
    const std::string origin = lower(it->value());
    for (const auto& o : core.options.allowed_origins)
      if (lower(o) == origin) return true;
    if (core.options.allow_same_origin) {
      const auto host = req.find(http::field::host);
      if (host != req.end() && !host->value().empty() &&
          (origin == "http://" + lower(host->value()) || origin == "https://" + lower(host->value())))
        return true;
    }
    return false;
  }

  void handle(WebServer::Core& core, http::request<http::string_body> req) {
    const std::string target(req.target());
    if (target.empty() || target.front() != '/')
      return reply_error(http::status::bad_request, "bad request target", false, &req);
    const std::string path = target.substr(0, std::min(target.find('?'), target.find('#')));

    if (lane_ == Lane::kReserve) {
      if (path == "/healthz" && req.method() == http::verb::get) {
        served_ = true;
        ++core.counters.reserve_served;
        return send(health_response(core, req), false);
      }
      return reply_error(http::status::service_unavailable, "too many web connections", false, &req);
    }
    // DNS rebinding: a page from another origin reaching us under its own name. /healthz stays open.
    if (path != "/healthz") {
      const auto host = req.find(http::field::host);
      if (host != req.end() && !host_allowed(host->value(), core.bound, core.options.allowed_hosts)) {
        ++core.counters.wrong_host;
        spdlog::warn("web client {}: Host '{}' is not this server: 421", peer_, std::string(host->value()));
        return reply_error(http::status::misdirected_request,
                           "Host '" + std::string(host->value()) + "' is not this server (see web_hosts)", false, &req);
      }
    }

    if (websocket::is_upgrade(req)) {
      if (path != "/ws") return reply_error(http::status::not_found, "no WebSocket at " + path, false, &req);
      if (!origin_allowed(core, req)) {
        ++core.counters.ws_refused;
        spdlog::warn("web client {}: WebSocket refused: origin '{}' not allowed", peer_,
                     std::string(req[http::field::origin]));
        return reply_error(http::status::forbidden, "origin not allowed", false, &req);
      }
      if (core.sessions.size() >= core.options.max_clients) {
        ++core.counters.ws_refused;
        return reply_error(http::status::service_unavailable,
                           "too many web clients (max " + std::to_string(core.options.max_clients) + ")", false, &req);
      }
      // The connection becomes a WebSocket session, under the same id; this HTTP session ends here.
      auto ws = std::make_shared<WsSession>(std::move(stream_), core.shared_from_this(), peer_);
      closed_ = true;
      ws->run(std::move(req), id_);
      return;
    }
    if (req.method() != http::verb::get) {
      auto res = make_text(http::status::method_not_allowed, "method not allowed: only GET\n", req);
      res.set(http::field::allow, "GET");
      return send(std::move(res), false);
    }
    const bool keep = req.keep_alive();
    if (path == "/ws") return reply_error(http::status::upgrade_required, "/ws is a WebSocket", keep, &req);
    if (path == "/metrics") {
      std::string body;
      try {
        body = core.callbacks.metrics_text ? core.callbacks.metrics_text() : std::string();
      } catch (const std::exception& e) {
        return reply_error(http::status::internal_server_error, std::string("metrics: ") + e.what(), keep, &req);
      }
      auto res = make_text(http::status::ok, std::move(body), req);
      res.set(http::field::content_type, prometheus::kContentType);
      return send(std::move(res), keep);
    }
    if (path == "/healthz") return send(health_response(core, req), keep);
    if (path == "/status") {
      json body;
      try {
        body = core.callbacks.status ? core.callbacks.status() : json::object();
      } catch (const std::exception& e) {
        return reply_error(http::status::internal_server_error, std::string("status: ") + e.what(), keep, &req);
      }
      auto res = make_text(http::status::ok, body.dump(-1, ' ', false, json::error_handler_t::replace), req);
      res.set(http::field::content_type, "application/json");
      return send(std::move(res), keep);
    }
    serve_file(core, target, req);
  }

  void serve_file(const WebServer::Core& core, const std::string& target, const http::request<http::string_body>& req) {
    const bool keep = req.keep_alive();
    if (core.root.empty()) return reply_error(http::status::not_found, "not found", keep, &req);
    const auto file = resolve_static_path(core.root, target);
    if (!file) return reply_error(http::status::bad_request, "bad path", false, &req);
    std::error_code fec;
    if (!fs::is_regular_file(*file, fec)) return reply_error(http::status::not_found, "not found", keep, &req);
    const auto size = fs::file_size(*file, fec);
    if (fec || size > core.options.max_file)
      return reply_error(http::status::forbidden, "file too large to serve", keep, &req);
    http::file_body::value_type body;
    beast::error_code ec;
    body.open(file->c_str(), beast::file_mode::scan, ec);
    if (ec) return reply_error(http::status::not_found, "not found", keep, &req);
    http::response<http::file_body> res{http::status::ok, req.version(), std::move(body)};
    res.set(http::field::server, kServerName);
    res.set(http::field::content_type, content_type_for(file->filename().string()));
    res.set(http::field::cache_control, "no-cache");
    res.set("X-Content-Type-Options", "nosniff");
    if (content_type_for(file->filename().string()).substr(0, 9) == "text/html")
      res.set("Content-Security-Policy", kHtmlPolicy);
    res.prepare_payload();
    send(std::move(res), keep);
  }

  static http::response<http::string_body> health_response(const WebServer::Core& core,
                                                           const http::request<http::string_body>& req) {
    std::optional<std::string> reason;
    try {
      if (core.callbacks.health) reason = core.callbacks.health();
    } catch (const std::exception& e) {
      reason = std::string("health check failed: ") + e.what();
    }
    if (!reason) return make_text(http::status::ok, "ok\n", req);
    return make_text(http::status::service_unavailable, *reason + "\n", req);
  }

  static http::response<http::string_body> make_text(http::status status, std::string body,
                                                     const http::request<http::string_body>& req) {
    http::response<http::string_body> res{status, req.version()};
    res.set(http::field::server, kServerName);
    res.set(http::field::content_type, "text/plain; charset=utf-8");
    res.set(http::field::cache_control, "no-store");
    res.set("X-Content-Type-Options", "nosniff");
    res.body() = std::move(body);
    res.prepare_payload();
    return res;
  }

  void reply_error(http::status status, const std::string& message, bool keep,
                   const http::request<http::string_body>* req) {
    http::request<http::string_body> fallback;
    fallback.version(11);
    auto res = make_text(status, message + "\n", req ? *req : fallback);
    send(std::move(res), keep);
  }

  template <class Body>
  void send(http::response<Body>&& res, bool keep) {
    auto core = core_.lock();
    if (!core || closed_) return;
    ++core->counters.http_requests;
    if (res.result_int() >= 400) ++core->counters.http_errors;
    res.keep_alive(keep);
    auto msg = std::make_shared<http::response<Body>>(std::move(res));
    stream_.expires_after(core->options.write_timeout);
    http::async_write(stream_, *msg, [self = shared_from_this(), msg, keep](const boost::system::error_code& ec,
                                                                              std::size_t) {
      if (self->closed_) return;
      if (ec) {
        if (!is_normal_web_close(ec)) spdlog::debug("web client {} write error: {}", self->peer_, ec.message());
        return self->close();
      }
      if (!keep) return self->linger_close();
      self->read();
    });
  }

  // Half-closes, then reads and discards what the client still sends until it closes (bounded by the
  // read deadline): closing with unread input would send a reset that can destroy our answer in flight.
  void linger_close() {
    auto core = core_.lock();
    if (!core || closed_) return close();
    boost::system::error_code ignored;
    stream_.socket().shutdown(tcp::socket::shutdown_send, ignored);
    stream_.expires_after(std::min(core->options.read_timeout, std::chrono::milliseconds(2000)));
    drain();
  }

  void drain() {
    stream_.async_read_some(asio::buffer(drain_), [self = shared_from_this()](const boost::system::error_code& ec,
                                                                              std::size_t) {
      if (self->closed_) return;
      if (ec) return self->close();
      self->drain();
    });
  }

  std::string peer_;
  beast::tcp_stream stream_;
  std::weak_ptr<WebServer::Core> core_;
  std::uint64_t id_ = 0;  // in core's server, on lane_
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
  std::array<char, 4096> drain_{};
  Lane lane_;
  asio::ip::address address_;
  bool served_ = false;  // reserve lane: /healthz answered
  bool closed_ = false;
};

}  // namespace

// ---------------------------------------------------------------------------------------------------

void WebServer::Core::admit(tcp::socket socket, Lane lane) {
  auto s = std::make_shared<HttpSession>(std::move(socket), shared_from_this(), lane);
  s->start(server.add(lane, s, s->address()));
}

void WebServer::Core::fan_out(const Message& m, bool telemetry) {
  ++counters.published;
  auto current = sessions;  // a push may close a session
  for (const auto& s : current) s->push(m, telemetry);
}

void WebServer::Core::publish_telemetry(json body) {
  if (server.stopped() || sessions.empty() || !body.is_object()) return;  // nobody listens: build nothing
  body["type"] = "telemetry";
  body["seq"] = ++telemetry_seq;
  fan_out(make_message(body.dump(-1, ' ', false, json::error_handler_t::replace)), true);
}

WebServer::WebServer(asio::io_context& io, const tcp::endpoint& endpoint, Options options, Callbacks callbacks) {
  if (options.max_clients == 0 || options.max_connections == 0 || options.max_queued_events == 0 ||
      options.max_message == 0 || options.max_header == 0)
    throw std::invalid_argument(
        "WebServer: max_clients, max_connections, max_queued_events, max_message and max_header must be positive");
  if (options.read_timeout.count() <= 0 || options.write_timeout.count() <= 0 || options.idle_timeout.count() <= 0)
    throw std::invalid_argument("WebServer: read, write and idle timeouts must be positive");
  fs::path root;
  if (!options.web_root.empty()) {
    std::error_code ec;
    root = fs::canonical(options.web_root, ec);
    if (ec || !fs::is_directory(root, ec))
      throw std::invalid_argument("WebServer: web_root '" + options.web_root.string() + "' is not a directory");
  }
  core_ = std::make_shared<Core>(io, endpoint, std::move(options), std::move(callbacks));
  core_->root = std::move(root);
  core_->bound = core_->server.local_endpoint();
  if (core_->options.telemetry_period > std::chrono::nanoseconds::zero() && core_->callbacks.telemetry) {
    std::weak_ptr<Core> weak = core_;
    core_->ticker = std::make_unique<TelemetryTicker>(io, core_->options.telemetry_period, [weak] {
      auto core = weak.lock();
      if (!core || core->sessions.empty()) return;  // nobody listens: build nothing
      core->publish_telemetry(core->callbacks.telemetry());
    });
  }
}

WebServer::~WebServer() { stop(); }

void WebServer::start() {
  std::weak_ptr<Core> weak = core_;
  core_->server.start([weak](tcp::socket socket, Lane lane) {
    if (auto core = weak.lock()) core->admit(std::move(socket), lane);
  });
  if (core_->ticker) core_->ticker->start();
}

void WebServer::stop() {
  if (core_->server.stopped()) return;
  if (core_->ticker) core_->ticker->stop();
  core_->server.stop();
  core_->sessions.clear();
}

void WebServer::publish(std::string_view line) {
  while (!line.empty() && (line.back() == '\n' || line.back() == '\r' || line.back() == ' ')) line.remove_suffix(1);
  if (core_->server.stopped() || line.empty() || core_->sessions.empty()) return;
  const bool telemetry = top_level_type(line) == std::optional<std::string_view>("telemetry");
  core_->fan_out(make_message(std::string(line)), telemetry);
}

void WebServer::publish_event(const json& event) {
  if (core_->server.stopped() || core_->sessions.empty()) return;
  json e = event.is_object() ? event : json{{"value", event}};
  e["type"] = "event";
  core_->fan_out(make_message(e.dump(-1, ' ', false, json::error_handler_t::replace)), false);
}

void WebServer::publish_telemetry(json body) { core_->publish_telemetry(std::move(body)); }

tcp::endpoint WebServer::local_endpoint() const { return core_->server.local_endpoint(); }
std::size_t WebServer::clients() const noexcept { return core_->sessions.size(); }

WebServer::Counters WebServer::counters() const {
  Counters c = core_->counters;
  c.clients = core_->sessions.size();
  c.connections = core_->server.size();
  c.connections_refused = core_->server.reserve_refused();
  c.accept_backoffs = core_->server.accept_backoffs();
  return c;
}

json WebServer::metrics() const {
  const Counters c = counters();
  return {{"clients", c.clients},
          {"connections", c.connections},
          {"http_requests", c.http_requests},
          {"http_errors", c.http_errors},
          {"ws_accepted", c.ws_accepted},
          {"ws_refused", c.ws_refused},
          {"connections_refused", c.connections_refused},
          {"reserve_served", c.reserve_served},
          {"wrong_host", c.wrong_host},
          {"accept_backoffs", c.accept_backoffs},
          {"published", c.published},
          {"sent", c.sent},
          {"telemetry_dropped", c.telemetry_dropped},
          {"events_dropped", c.events_dropped},
          {"dropped", c.dropped},
          {"client_messages", c.client_messages},
          {"closed_slow", c.closed_slow},
          {"max_queued", c.max_queued},
          {"queue_limit", core_->options.max_queued_events + 1}};
}

}  // namespace hbeam::daemon
