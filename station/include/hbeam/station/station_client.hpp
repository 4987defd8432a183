#pragma once
// Master-side client of one station: connect with a deadline, one request at a time, replies matched
// by transaction id (stale and unknown ids dropped), telemetry events delivered to a callback.

#include <array>
#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <system_error>

#include "hbeam/protocol/byte_io.hpp"
#include "hbeam/protocol/messages.hpp"
#include "hbeam/station/detail/asio.hpp"  // first: see there

namespace hbeam::station {

/// Client-side errors that are not the station's exceptions nor socket errors.
enum class ClientError {
  kBadReply = 1,           ///< the reply's payload does not decode as the expected type
  kRequestInProgress = 2,  ///< a request is already outstanding (one at a time)
  kNotConnected = 3,       ///< no connection (never connected, or closed)
  kTimedOut = 4,           ///< the deadline passed before the connection or the reply
};

/// Category of ClientError ("hbeam.station_client").
[[nodiscard]] const std::error_category& client_error_category() noexcept;
/// Makes an error_code of client_error_category().
[[nodiscard]] std::error_code make_error_code(ClientError e) noexcept;

}  // namespace hbeam::station

/// ClientError converts implicitly to std::error_code.
template <>
struct std::is_error_code_enum<hbeam::station::ClientError> : std::true_type {};

namespace hbeam::station {

/// Asynchronous master-side client of one station, on a caller's executor (not thread-safe: use it
/// from the executor's thread). Errors: ClientError, a station refusal as protocol::ExceptionCode
/// (exception_category()), or a socket error (std::system_category()).
class StationClient {
 public:
  /// Clock durations for deadlines.
  using Duration = std::chrono::steady_clock::duration;
  /// Completion of async_connect.
  using ConnectHandler = std::function<void(std::error_code)>;
  /// Completion of a raw call: the reply frame (valid during the call only) or an error.
  using RawHandler = std::function<void(std::error_code, const protocol::Frame&)>;
  /// Receives each telemetry event.
  using TelemetryHandler = std::function<void(const protocol::TelemetryEvent&)>;

  /// A client that will run on executor ex.
  explicit StationClient(boost::asio::any_io_executor ex);
  /// Closes the connection; pending handlers are not called afterwards.
  ~StationClient();
  StationClient(const StationClient&) = delete;
  StationClient& operator=(const StationClient&) = delete;

  /// Connects (TCP_NODELAY) within timeout; completes with {} or an error (kTimedOut on deadline).
  void async_connect(const boost::asio::ip::tcp::endpoint& endpoint, Duration timeout,
                     ConnectHandler handler);

  /// Sends a request with function fn and payload, and completes with the matching reply: {} for a
  /// response, the ExceptionCode for an exception, kTimedOut, kRequestInProgress, kNotConnected.
  void async_call_raw(protocol::FunctionCode fn, std::span<const std::uint8_t> payload, Duration timeout,
                      RawHandler handler);

  /// Typed call: sends req and completes with its decoded Request::Reply (kBadReply if it does not decode).
  template <class Request>
  void async_call(const Request& req, Duration timeout,
                  std::function<void(std::error_code, typename Request::Reply)> handler) {
    std::array<std::uint8_t, Request::kWireSize + 1> payload{};
    protocol::ByteWriter w(payload);
    req.encode(w);
    async_call_raw(Request::kFunction, std::span<const std::uint8_t>(payload.data(), Request::kWireSize),
                   timeout, [h = std::move(handler)](std::error_code ec, const protocol::Frame& f) {
                     using Reply = typename Request::Reply;
                     if (ec) return h(ec, Reply{});
                     const auto reply = Reply::decode(f.payload);
                     if (!reply) return h(ClientError::kBadReply, Reply{});
                     h({}, *reply);
                   });
  }

  /// Sets the callback for telemetry events (replaces any previous one).
  void set_telemetry_handler(TelemetryHandler handler);
  /// Station id put in requests (default protocol::kAnyStation).
  void set_station_id(std::uint8_t id) noexcept;
  /// Closes the connection; an outstanding call completes with kNotConnected.
  void close();

  /// True while connected.
  [[nodiscard]] bool is_open() const noexcept;
  /// Replies dropped because their transaction id was stale (a reply to an abandoned request).
  [[nodiscard]] std::size_t stale_replies() const noexcept;
  /// Replies dropped because their transaction id or function was unknown.
  [[nodiscard]] std::size_t unknown_replies() const noexcept;
  /// Telemetry events received.
  [[nodiscard]] std::uint64_t telemetry_received() const noexcept;
  /// Framing errors in the station's byte stream.
  [[nodiscard]] std::size_t decode_errors() const noexcept;

  struct Impl;  ///< implementation, shared with pending handlers

 private:
  std::shared_ptr<Impl> impl_;
};

/// A blocking facade over StationClient with its own io_context, for tools, tests and benchmarks.
/// Every call returns within its deadline; telemetry is delivered while a call runs or in run_for().
class BlockingStationClient {
 public:
  /// Clock durations for deadlines.
  using Duration = StationClient::Duration;

  /// A disconnected client with its own io_context.
  BlockingStationClient();
  /// Closes the connection.
  ~BlockingStationClient();
  BlockingStationClient(const BlockingStationClient&) = delete;
  BlockingStationClient& operator=(const BlockingStationClient&) = delete;

  /// Connects within timeout.
  [[nodiscard]] std::error_code connect(const boost::asio::ip::tcp::endpoint& endpoint, Duration timeout);

  /// Sends req and waits for its reply (into out) within timeout.
  template <class Request>
  [[nodiscard]] std::error_code call(const Request& req, typename Request::Reply& out, Duration timeout) {
    bool done = false;
    std::error_code result;
    client_.async_call(req, timeout, [&](std::error_code ec, typename Request::Reply reply) {
      done = true;
      result = ec;
      out = reply;
    });
    return wait(done, result);
  }

  /// Runs the client's handlers (delivering telemetry) for d; returns the number of handlers run.
  std::size_t run_for(Duration d);
  /// The underlying asynchronous client (telemetry handler, station id, counters).
  [[nodiscard]] StationClient& client() noexcept { return client_; }
  /// Closes the connection.
  void close();

 private:
  std::error_code wait(const bool& done, std::error_code& result);

  boost::asio::io_context io_;
  StationClient client_;
};

}  // namespace hbeam::station
