#pragma once
/// @file The web server: HTTP/1.1 and WebSocket (Boost.Beast) on a caller's io_context. It serves the
/// browser twin's static files, /status, /metrics, /healthz and the read-only /ws stream. It knows no
/// Cell: the caller gives callbacks. A slow WebSocket client never slows the io_context nor grows
/// memory: bounded event queue, only the newest telemetry waits, what does not fit is dropped and counted.

#include "hbeam/station/detail/asio.hpp"  // first: see there

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace hbeam::daemon {

/// HTTP + WebSocket server (single-threaded: every callback and member function runs on the io_context's thread).
class WebServer {
 public:
  /// Limits and deadlines (wall time).
  struct Options {
    /// Origins allowed to open /ws ("http://host:port", compared exactly, case-insensitively).
    std::vector<std::string> allowed_origins;
    /// Also allow the page's own origin: "http://" + the request's Host header.
    bool allow_same_origin = true;
    /// Allow a /ws request without an Origin header (non-browser clients; browsers always send one).
    bool allow_missing_origin = true;
    std::size_t max_message = 4096;       ///< largest client WebSocket message and HTTP request body, bytes
    std::size_t max_header = 8192;        ///< largest HTTP request header, bytes
    std::size_t max_clients = 64;         ///< WebSocket clients at once; more get 503
    std::size_t max_connections = 128;    ///< HTTP connections at once (WebSocket ones included); more: reserve lane
    std::size_t max_connections_per_peer = 32;  ///< connections per non-loopback address (0: no limit)
    std::size_t reserve_connections = 8;  ///< reserve lane connections: one request each, only /healthz served
    std::chrono::milliseconds reserve_timeout{2000};  ///< a reserve lane connection's whole life
    /// Host names (besides the bound address, and localhost on a loopback bind) a request may name in its
    /// Host header: "name" (on the bound port) or "name:port". Other hosts get 421 (DNS rebinding),
    /// except on /healthz.
    std::vector<std::string> allowed_hosts;
    std::size_t max_queued_events = 256;  ///< events waiting per WebSocket client; more drop the oldest
    std::chrono::milliseconds read_timeout{10000};   ///< reading one HTTP request, and the WebSocket handshake
    std::chrono::milliseconds write_timeout{2000};   ///< one write; a client not reading this long is closed
    std::chrono::milliseconds idle_timeout{30000};   ///< a silent WebSocket (pings unanswered) is closed
    std::filesystem::path web_root;                  ///< static files; empty: no static files (404)
    std::size_t max_file = 8U << 20U;                ///< larger static files are refused (bounds a response)
    int send_buffer_bytes = 65536;                   ///< SO_SNDBUF per connection; 0 = default
    /// Wall time between telemetry messages the server builds itself (its own TelemetryTicker) from
    /// Callbacks::telemetry; zero: none (the caller publishes telemetry, as the daemon does).
    std::chrono::nanoseconds telemetry_period{0};
  };

  /// What the server asks the caller for.
  struct Callbacks {
    std::function<nlohmann::json()> status;                 ///< GET /status body
    std::function<std::string()> metrics_text;              ///< GET /metrics body (Prometheus text)
    std::function<std::optional<std::string>()> health;     ///< nullopt: healthy; else why not (503)
    /// Telemetry body (everything but "type" and "seq"), used when Options::telemetry_period > 0.
    std::function<nlohmann::json()> telemetry;
  };

  /// Counters since start.
  struct Counters {
    std::size_t clients = 0;              ///< WebSocket clients connected now
    std::size_t connections = 0;          ///< TCP connections open now (HTTP and WebSocket)
    std::uint64_t http_requests = 0;      ///< HTTP requests answered
    std::uint64_t http_errors = 0;        ///< of which answered 4xx/5xx
    std::uint64_t ws_accepted = 0;        ///< WebSocket handshakes accepted
    std::uint64_t ws_refused = 0;         ///< WebSocket upgrades refused (origin, max_clients)
    std::uint64_t connections_refused = 0;  ///< reserve lane connections (max_connections) not served /healthz
    std::uint64_t reserve_served = 0;     ///< /healthz answered on the reserve lane
    std::uint64_t wrong_host = 0;         ///< requests refused for their Host header (421)
    std::uint64_t accept_backoffs = 0;    ///< accept paused for want of descriptors
    std::uint64_t published = 0;          ///< messages given to publish() (or built as telemetry)
    std::uint64_t sent = 0;               ///< messages written, summed over clients
    std::uint64_t telemetry_dropped = 0;  ///< telemetry replaced before it was written, summed over clients
    std::uint64_t events_dropped = 0;     ///< events dropped by full queues, summed over clients
    std::uint64_t dropped = 0;            ///< telemetry_dropped + events_dropped
    std::uint64_t client_messages = 0;    ///< messages clients sent (answered with an error, never acted on)
    std::uint64_t closed_slow = 0;        ///< clients closed by the write deadline
    std::size_t max_queued = 0;           ///< most messages ever waiting for one client (<= max_queued_events + 1)
  };

  /// Binds and listens on endpoint (throws boost::system::system_error, e.g. port in use; std::invalid_argument
  /// for zero limits).
  WebServer(boost::asio::io_context& io, const boost::asio::ip::tcp::endpoint& endpoint, Options options,
            Callbacks callbacks);
  ~WebServer();
  WebServer(const WebServer&) = delete;
  WebServer& operator=(const WebServer&) = delete;

  /// Starts accepting (and the telemetry ticker when configured).
  void start();
  /// Stops accepting, closes every connection.
  void stop();
  /// Sends one JSON object text (a twin stream line; a trailing newline is removed) to every WebSocket
  /// client. A top-level "type":"telemetry" message replaces any telemetry still waiting for a client;
  /// anything else is queued as an event.
  void publish(std::string_view json_line);
  /// Sends an event object ("type":"event" is added) to every WebSocket client.
  void publish_event(const nlohmann::json& event);
  /// Sends a telemetry body (an object; "type":"telemetry" and "seq" are added) to every WebSocket
  /// client, where it replaces any telemetry still unsent. With no client nothing is built.
  void publish_telemetry(nlohmann::json body);
  /// WebSocket clients connected now (those telemetry goes to).
  [[nodiscard]] std::size_t clients() const noexcept;
  /// The bound endpoint (real port when bound to 0).
  [[nodiscard]] boost::asio::ip::tcp::endpoint local_endpoint() const;
  /// The counters now.
  [[nodiscard]] Counters counters() const;
  /// The counters as JSON.
  [[nodiscard]] nlohmann::json metrics() const;

  struct Core;  ///< implementation, shared with sessions

 private:
  std::shared_ptr<Core> core_;
};

/// The top-level "type" string of a JSON object text, found without parsing the whole text; nullopt when
/// the text is not an object or has no top-level string "type".
[[nodiscard]] std::optional<std::string_view> top_level_type(std::string_view json_text) noexcept;

/// True when a request naming `host` (its Host header, "name[:port]") is meant for a server bound to
/// `bound` (address and real port): the bound address, any IP literal on a wildcard bind, localhost
/// and loopback literals on a loopback or wildcard bind, or one of `names` ("name" on the bound port, or
/// "name:port"). Names compare case-insensitively, a trailing dot ignored; no port means port 80.
[[nodiscard]] bool host_allowed(std::string_view host, const boost::asio::ip::tcp::endpoint& bound,
                                const std::vector<std::string>& names);

/// Content-Type for a file name's extension ("application/octet-stream" when unknown).
[[nodiscard]] std::string_view content_type_for(std::string_view filename) noexcept;

/// Maps a request target to a file under root: percent-decoded, query dropped, "/" -> index.html.
/// nullopt for a path that tries to leave root (a ".." segment, a backslash, NUL, an absolute escape or
/// a symlink pointing outside root).
[[nodiscard]] std::optional<std::filesystem::path> resolve_static_path(const std::filesystem::path& root,
                                                                       std::string_view target);

}  // namespace hbeam::daemon
