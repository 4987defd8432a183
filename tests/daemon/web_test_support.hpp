#pragma once
// Helpers of the web tests: an HTTP client and a WebSocket client with deadlines (Beast, loopback), and
// checks of Prometheus text.

#include "hbeam/station/detail/asio.hpp"  // first: see there

#include "hbeam/daemon/detail/beast.hpp"

#include <chrono>
#include <map>
#include <optional>
#include <regex>
#include <sstream>
#include <string>

namespace hbeam::daemon::test::web {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using asio::ip::tcp;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

/// Deadline of one client operation.
inline constexpr auto kDeadline = 5s;

// ---------------------------------------------------------------------------------------------------
// Clients. Every operation is asynchronous on the client's own io_context, run for a bounded time.

/// Runs io until done or the deadline.
inline bool run_until(asio::io_context& io, const bool& done, std::chrono::milliseconds limit = kDeadline) {
  io.restart();
  const auto end = Clock::now() + limit;
  while (!done && Clock::now() < end) io.run_one_for(20ms);
  return done;
}

struct HttpResult {
  unsigned status = 0;
  std::string body;
  std::map<std::string, std::string> headers;
};

inline std::optional<HttpResult> http_request(std::uint16_t port, http::verb method, const std::string& target,
                                       const std::map<std::string, std::string>& headers = {}) {
  asio::io_context io;
  beast::tcp_stream stream(io);
  stream.expires_after(kDeadline);
  bool done = false;
  boost::system::error_code result;
  stream.async_connect(tcp::endpoint(asio::ip::make_address_v4("127.0.0.1"), port),
                       [&](const boost::system::error_code& ec) {
                         done = true;
                         result = ec;
                       });
  if (!run_until(io, done) || result) return std::nullopt;
  http::request<http::string_body> req{method, target, 11};
  req.set(http::field::host, "127.0.0.1:" + std::to_string(port));
  for (const auto& [k, v] : headers) req.set(k, v);
  req.prepare_payload();
  done = false;
  http::async_write(stream, req, [&](const boost::system::error_code& ec, std::size_t) {
    done = true;
    result = ec;
  });
  if (!run_until(io, done) || result) return std::nullopt;
  beast::flat_buffer buffer;
  http::response<http::string_body> res;
  done = false;
  http::async_read(stream, buffer, res, [&](const boost::system::error_code& ec, std::size_t) {
    done = true;
    result = ec;
  });
  if (!run_until(io, done) || result) return std::nullopt;
  HttpResult out{res.result_int(), res.body(), {}};
  for (const auto& f : res) out.headers[std::string(f.name_string())] = std::string(f.value());
  return out;
}

inline std::optional<HttpResult> get(std::uint16_t port, const std::string& target) {
  return http_request(port, http::verb::get, target);
}

/// Writes raw bytes and reads until the server closes (bounded); returns what was read.
inline std::string raw_exchange(std::uint16_t port, const std::string& bytes) {
  asio::io_context io;
  tcp::socket socket(io);
  bool done = false;
  boost::system::error_code result;
  socket.async_connect(tcp::endpoint(asio::ip::make_address_v4("127.0.0.1"), port),
                       [&](const boost::system::error_code& ec) {
                         done = true;
                         result = ec;
                       });
  if (!run_until(io, done) || result) return {};
  done = false;
  asio::async_write(socket, asio::buffer(bytes), [&](const boost::system::error_code&, std::size_t) { done = true; });
  if (!run_until(io, done)) return {};
  std::string in;
  done = false;
  asio::async_read(socket, asio::dynamic_buffer(in), [&](const boost::system::error_code&, std::size_t) { done = true; });
  (void)run_until(io, done);
  return in;
}

/// A WebSocket client with deadlines.
class WsClient {
 public:
  /// Connects with an optional SO_RCVBUF (before connect, so the window stays small).
  bool connect(std::uint16_t port, int receive_buffer = 0) {
    auto& sock = beast::get_lowest_layer(ws_).socket();
    boost::system::error_code ec;
    sock.open(tcp::v4(), ec);
    if (ec) return false;
    if (receive_buffer > 0) sock.set_option(asio::socket_base::receive_buffer_size(receive_buffer), ec);
    bool done = false;
    boost::system::error_code result;
    beast::get_lowest_layer(ws_).expires_after(kDeadline);
    beast::get_lowest_layer(ws_).async_connect(tcp::endpoint(asio::ip::make_address_v4("127.0.0.1"), port),
                                               [&](const boost::system::error_code& e) {
                                                 done = true;
                                                 result = e;
                                               });
    port_ = port;
    return run_until(io_, done) && !result;
  }

  /// Handshakes on /ws (with Origin when given); returns the HTTP status of the server's answer.
  unsigned handshake(const std::optional<std::string>& origin, const std::string& target = "/ws") {
    ws_.set_option(websocket::stream_base::decorator([origin](websocket::request_type& req) {
      if (origin) req.set(http::field::origin, *origin);
    }));
    bool done = false;
    boost::system::error_code result;
    ws_.async_handshake(res_, "127.0.0.1:" + std::to_string(port_), target, [&](const boost::system::error_code& ec) {
      done = true;
      result = ec;
    });
    if (!run_until(io_, done)) return 0;
    beast::get_lowest_layer(ws_).expires_never();
    return res_.result_int();
  }

  /// Reads one message (nullopt on error or deadline).
  std::optional<std::string> read(std::chrono::milliseconds limit = kDeadline) {
    bool done = false;
    boost::system::error_code result;
    beast::flat_buffer buffer;
    ws_.async_read(buffer, [&](const boost::system::error_code& ec, std::size_t) {
      done = true;
      result = ec;
    });
    if (!run_until(io_, done, limit)) {
      close();
      return std::nullopt;
    }
    last_error_ = result;
    if (result) return std::nullopt;
    return beast::buffers_to_string(buffer.data());
  }

  bool write(const std::string& text) {
    bool done = false;
    boost::system::error_code result;
    ws_.async_write(asio::buffer(text), [&](const boost::system::error_code& ec, std::size_t) {
      done = true;
      result = ec;
    });
    return run_until(io_, done) && !result;
  }

  void close() {
    boost::system::error_code ignored;
    beast::get_lowest_layer(ws_).socket().close(ignored);
  }

  [[nodiscard]] boost::system::error_code last_error() const { return last_error_; }
  [[nodiscard]] websocket::close_reason reason() const { return ws_.reason(); }

 private:
  asio::io_context io_;
  websocket::stream<beast::tcp_stream> ws_{io_};
  websocket::response_type res_;
  std::uint16_t port_ = 0;
  boost::system::error_code last_error_;
};

// ---------------------------------------------------------------------------------------------------
// Prometheus text: every line a comment or `name{labels} value`.

inline bool parses_as_prometheus(const std::string& text, std::string& bad_line) {
  static const std::regex comment(R"(^# (HELP [a-zA-Z_:][a-zA-Z0-9_:]* .*|TYPE [a-zA-Z_:][a-zA-Z0-9_:]* (counter|gauge|histogram|summary|untyped))$)");
  static const std::regex sample(
      R"(^[a-zA-Z_:][a-zA-Z0-9_:]*(\{[a-zA-Z_][a-zA-Z0-9_]*="(\\.|[^"\\\n])*"(,[a-zA-Z_][a-zA-Z0-9_]*="(\\.|[^"\\\n])*")*\})? (-?[0-9]+(\.[0-9]+)?([eE][-+]?[0-9]+)?|NaN|\+Inf|-Inf)$)");
  if (text.empty() || text.back() != '\n') {
    bad_line = "(no final newline)";
    return false;
  }
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (std::regex_match(line, comment) || std::regex_match(line, sample)) continue;
    bad_line = line;
    return false;
  }
  return true;
}

/// The value of the sample line starting with `prefix ` (nullopt when absent).
inline std::optional<double> sample_value(const std::string& text, const std::string& prefix) {
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line))
    if (line.rfind(prefix + " ", 0) == 0) return std::stod(line.substr(prefix.size() + 1));
  return std::nullopt;
}

}  // namespace hbeam::daemon::test::web
