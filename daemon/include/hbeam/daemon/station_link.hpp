#pragma once
/// @file The daemon's link to one station: connect with a deadline, identify, and then requests
/// queued one at a time, each with a deadline. A lost link is retried with exponential backoff.

#include "hbeam/station/station_client.hpp"  // first: Asio headers (see station/detail/asio.hpp)

#include <chrono>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <string>
#include <system_error>
#include <type_traits>

#include "hbeam/protocol/messages.hpp"

namespace hbeam::daemon {

/// Deadlines and backoff of a link (wall time).
struct LinkTiming {
  std::chrono::milliseconds connect_timeout{1000};  ///< one connect attempt
  std::chrono::milliseconds request_timeout{500};   ///< one request
  std::chrono::milliseconds backoff_min{100};       ///< first retry delay
  std::chrono::milliseconds backoff_max{5000};      ///< longest retry delay
};

/// True when ec means the link itself failed (timeout, socket error, not connected), as opposed to
/// the station refusing a request or a reply that did not decode.
[[nodiscard]] bool is_link_failure(std::error_code ec) noexcept;

/// One station link. Not thread-safe: use it from the io_context's thread.
class StationLink {
 public:
  /// Where the link stands.
  enum class Status { kDown, kConnecting, kUp };
  /// Called when the link is up (identified, INIT left for SAFE) with the station's state reply.
  using UpHandler = std::function<void(const protocol::StateReply&)>;
  /// Called once when an up link fails.
  using DownHandler = std::function<void(std::error_code)>;

  /// A link to the station at endpoint that must identify as role/id.
  StationLink(boost::asio::any_io_executor ex, std::string name, protocol::StationRole role, std::uint8_t id,
              boost::asio::ip::tcp::endpoint endpoint, LinkTiming timing);
  ~StationLink();
  StationLink(const StationLink&) = delete;
  StationLink& operator=(const StationLink&) = delete;

  /// Handlers for link up / down (set before start()).
  void set_handlers(UpHandler up, DownHandler down);
  /// Receives each telemetry event of the station.
  void set_telemetry_handler(station::StationClient::TelemetryHandler handler);
  /// Starts connecting (and reconnecting after failures).
  void start();
  /// Stops reconnecting and closes; queued requests complete with kNotConnected.
  void stop();

  /// Receives the wall time of every queued request the station answered (sent to reply; not called
  /// for timeouts or requests that found the link down). Runs on the io_context's thread.
  using RoundTripObserver = std::function<void(std::chrono::steady_clock::duration)>;
  /// Sets the round-trip observer (set before start()).
  void set_round_trip_observer(RoundTripObserver observer) { on_round_trip_ = std::move(observer); }

  /// Queues a request; the handler gets the reply or an error. Requests run one at a time in order.
  template <class Request>
  void call(const Request& req, std::function<void(std::error_code, typename Request::Reply)> handler) {
    constexpr bool kMotion = std::is_same_v<Request, protocol::MoveBaseRequest> ||
                             std::is_same_v<Request, protocol::RunProgramRequest>;
    queue_.push_back([this, req, fence = motion_fence_, h = std::move(handler)]() mutable {
      if (kMotion && fence != motion_fence_) {
        // Queued before a fault latched: never written. The handler runs after this op returns.
        ++motion_cancelled_;
        busy_ = false;
        boost::asio::post(retry_timer_.get_executor(), [this, h = std::move(h)]() mutable {
          h(std::make_error_code(std::errc::operation_canceled), typename Request::Reply{});
          pump();
        });
        return;
      }
      const auto sent = std::chrono::steady_clock::now();
      client_.async_call(req, timing_.request_timeout,
                         [this, sent, h = std::move(h)](std::error_code ec, typename Request::Reply reply) {
                           busy_ = false;
                           count_reply(ec, std::chrono::steady_clock::now() - sent);
                           if (is_link_failure(ec)) fail(ec);
                           h(ec, reply);
                           pump();
                         });
    });
    pump();
  }

  /// Cancels the motion requests (base moves, teach programs) queued and not yet written: they
  /// complete with operation_canceled and never reach the station. A latched fault calls it first.
  void cancel_queued_motion() noexcept { ++motion_fence_; }
  /// Motion requests cancelled by cancel_queued_motion().
  [[nodiscard]] std::uint64_t motion_cancelled() const noexcept { return motion_cancelled_; }

  /// Link status.
  [[nodiscard]] Status status() const noexcept { return status_; }
  /// True when up.
  [[nodiscard]] bool up() const noexcept { return status_ == Status::kUp; }
  /// Name for logs ("G", "W1").
  [[nodiscard]] const std::string& name() const noexcept { return name_; }
  /// Requests queued or in flight.
  [[nodiscard]] std::size_t queued() const noexcept { return queue_.size() + (busy_ ? 1 : 0); }
  /// Times the link came up.
  [[nodiscard]] std::uint64_t connects() const noexcept { return connects_; }
  /// Times an up link failed.
  [[nodiscard]] std::uint64_t failures() const noexcept { return failures_; }
  /// Request frames written to the station (queued requests and the bring-up's).
  [[nodiscard]] std::uint64_t frames_sent() const noexcept { return frames_sent_; }
  /// Frames received from the station: replies (refusals included) and telemetry events.
  [[nodiscard]] std::uint64_t frames_received() const noexcept;
  /// Replies dropped because their transaction id was stale (answers to abandoned requests).
  [[nodiscard]] std::uint64_t stale_replies() const noexcept { return client_.stale_replies(); }
  /// Replies dropped because their transaction id or function was unknown.
  [[nodiscard]] std::uint64_t unknown_replies() const noexcept { return client_.unknown_replies(); }
  /// Framing errors in the station's byte stream, plus replies whose payload did not decode.
  [[nodiscard]] std::uint64_t bad_frames() const noexcept { return client_.decode_errors() + bad_replies_; }
  /// The endpoint.
  [[nodiscard]] const boost::asio::ip::tcp::endpoint& endpoint() const noexcept { return endpoint_; }

 private:
  void connect();
  void on_connected();
  void retry_later();
  void fail(std::error_code ec);
  void pump();
  void count_reply(std::error_code ec, std::chrono::steady_clock::duration elapsed);

  station::StationClient client_;
  boost::asio::steady_timer retry_timer_;
  std::string name_;
  protocol::StationRole role_;
  std::uint8_t id_;
  boost::asio::ip::tcp::endpoint endpoint_;
  LinkTiming timing_;
  Status status_ = Status::kDown;
  bool stopped_ = true;
  bool busy_ = false;
  std::uint64_t generation_ = 0;  // bumps on every failure, so stale bring-up steps stop
  std::chrono::milliseconds backoff_;
  std::deque<std::function<void()>> queue_;
  std::uint64_t motion_fence_ = 0;      // bumped by cancel_queued_motion()
  std::uint64_t motion_cancelled_ = 0;  // motion requests it cancelled
  UpHandler on_up_;
  DownHandler on_down_;
  std::uint64_t connects_ = 0;
  std::uint64_t failures_ = 0;
  std::uint64_t frames_sent_ = 0;
  std::uint64_t replies_ = 0;      // reply frames matched to a request
  std::uint64_t bad_replies_ = 0;  // of which the payload did not decode
  RoundTripObserver on_round_trip_;
};

}  // namespace hbeam::daemon
