#include "hbeam/station/station_client.hpp"

#include <string>
#include <utility>

#include "hbeam/protocol/frame_decoder.hpp"
#include "hbeam/protocol/transaction_tracker.hpp"

namespace hbeam::station {

namespace asio = boost::asio;
using tcp = asio::ip::tcp;
namespace p = hbeam::protocol;
using Clock = std::chrono::steady_clock;

namespace {

class ClientCategory final : public std::error_category {
 public:
  const char* name() const noexcept override { return "hbeam.station_client"; }
  std::string message(int v) const override {
    switch (static_cast<ClientError>(v)) {
      case ClientError::kBadReply:
        return "bad_reply";
      case ClientError::kRequestInProgress:
        return "request_in_progress";
      case ClientError::kNotConnected:
        return "not_connected";
      case ClientError::kTimedOut:
        return "timed_out";
    }
    return "unknown client error";
  }
};

}  // namespace

const std::error_category& client_error_category() noexcept {
  static const ClientCategory category;
  return category;
}

std::error_code make_error_code(ClientError e) noexcept {
  return {static_cast<int>(e), client_error_category()};
}

struct StationClient::Impl : std::enable_shared_from_this<StationClient::Impl> {
  explicit Impl(asio::any_io_executor ex) : executor(ex), socket(ex), connect_timer(ex), call_timer(ex) {}

  void connect(const tcp::endpoint& ep, Duration timeout, ConnectHandler handler) {
    shutdown_socket();
    socket = tcp::socket(executor);
    const std::uint64_t gen = ++connect_generation;
    connect_timed_out = false;
    connect_timer.expires_after(timeout);
    connect_timer.async_wait([self = shared_from_this(), gen](const boost::system::error_code& ec) {
      if (ec || gen != self->connect_generation) return;
      self->connect_timed_out = true;
      boost::system::error_code ignored;
      self->socket.close(ignored);
    });
    socket.async_connect(
        ep, [self = shared_from_this(), gen, h = std::move(handler)](const boost::system::error_code& ec) {
          if (gen != self->connect_generation) return;  // superseded or closed
          self->connect_timer.cancel();
          if (self->connect_timed_out) return h(ClientError::kTimedOut);
          if (ec) return h(std::error_code(ec));
          boost::system::error_code ignored;
          self->socket.set_option(tcp::no_delay(true), ignored);
          boost::system::error_code nb;
          self->socket.non_blocking(true, nb);  // call() writes inline without ever blocking
          self->inline_writes = !nb;
          self->open = true;
          self->decoder.reset();
          self->read();
          h({});
        });
  }

  void call(p::FunctionCode fn, std::span<const std::uint8_t> payload, Duration timeout, RawHandler handler) {
    if (!open) return post_error(std::move(handler), ClientError::kNotConnected);
    // A write still flagged in progress is harmless once its request was answered: the station had
    // all its bytes, only the completion handler is still queued.
    if (pending || (writing && !answered))
      return post_error(std::move(handler), ClientError::kRequestInProgress);
    const std::uint16_t txn = tracker.begin(fn);
    const std::size_t n =
        p::encode_frame(p::FrameHeader{p::MessageKind::kRequest, txn, station_id, fn, 0}, payload, tx);
    if (n == 0) {
      tracker.abandon();
      return post_error(std::move(handler), ClientError::kBadReply);
    }
    pending = std::move(handler);
    call_deadline = Clock::now() + timeout;
    // The timer is re-armed only when this deadline is earlier than its expiry: back-to-back calls
    // then cost no timer system call, and a wake-up for an older deadline re-arms for this one.
    if (!call_timer_waiting || call_deadline < call_timer.expiry()) arm_call_timer();
    answered = false;
    // The socket is non-blocking: a request fits the empty send buffer, so it normally goes out here
    // with no completion to run; whatever does not fit is written asynchronously (same deadline).
    std::size_t done = 0;
    if (inline_writes) {
      boost::system::error_code ec;
      const std::size_t sent = socket.write_some(asio::buffer(tx.data(), n), ec);
      if (!ec && sent == n) {
        writing = false;
        return;
      }
      if (!ec) done = sent;  // would_block or another error: async_write retries it and reports
    }
    writing = true;
    const std::uint64_t seq = ++write_sequence;
    asio::async_write(socket, asio::buffer(tx.data() + done, n - done),
                      [self = shared_from_this(), seq](const boost::system::error_code& wec, std::size_t) {
                        if (seq == self->write_sequence) self->writing = false;
                        if (wec && self->open) self->fail(std::error_code(wec));
                      });
  }

  // One wait at a time on call_timer; each wake-up checks the current call's deadline.
  void arm_call_timer() {
    call_timer.expires_at(call_deadline);  // cancels a wait for a later expiry
    const std::uint64_t arm = ++call_timer_arms;
    call_timer_waiting = true;
    call_timer.async_wait([self = shared_from_this(), arm](const boost::system::error_code& ec) {
      if (arm != self->call_timer_arms) return;  // superseded by a re-arm
      self->call_timer_waiting = false;
      if (ec || !self->pending) return;
      if (Clock::now() < self->call_deadline) return self->arm_call_timer();  // a later call's deadline
      self->tracker.abandon();  // a late reply will be dropped as stale
      // A request that could not even be written leaves the stream unusable.
      if (self->writing)
        self->fail(ClientError::kTimedOut);
      else
        self->complete(ClientError::kTimedOut, {});
    });
  }

  void read() {
    socket.async_read_some(asio::buffer(rx),
                           [self = shared_from_this()](const boost::system::error_code& ec, std::size_t n) {
                             if (!self->open) return;
                             if (ec) return self->fail(std::error_code(ec));
                             std::span<const std::uint8_t> rest(self->rx.data(), n);
                             while (!rest.empty() && self->open) {
                               rest = rest.subspan(self->decoder.feed(rest));
                               self->drain();
                             }
                             if (self->open) self->read();
                           });
  }

  void drain() {
    while (open) {
      const p::DecodeResult r = decoder.next();
      if (r.status == p::DecodeStatus::kNeedMore) return;
      if (r.status == p::DecodeStatus::kError) {
        ++decode_errors;
        continue;
      }
      const p::Frame& f = r.frame;
      switch (tracker.match(f.header)) {
        case p::ReplyMatch::kCurrent:
          answered = true;
          if (f.header.kind == p::MessageKind::kException) {
            const auto ex = p::ExceptionPayload::decode(f.payload);
            complete(ex ? std::error_code(ex->code) : std::error_code(ClientError::kBadReply), f);
          } else {
            complete({}, f);
          }
          break;
        case p::ReplyMatch::kStale:
        case p::ReplyMatch::kUnknown:
          break;  // dropped; counted by the tracker
        case p::ReplyMatch::kNotReply:
          if (f.header.kind == p::MessageKind::kEvent && f.header.function == p::FunctionCode::kTelemetry) {
            if (const auto e = p::TelemetryEvent::decode(f.payload)) {
              ++telemetry_count;
              if (telemetry) telemetry(*e);
            }
          }
          break;
      }
    }
  }

  void complete(std::error_code ec, const p::Frame& f) {
    // call_timer stays armed: its wake-up finds no call (or a later deadline) and costs nothing here.
    RawHandler h = std::move(pending);
    pending = nullptr;
    if (h) h(ec, f);
  }

  void post_error(RawHandler handler, std::error_code ec) {
    asio::post(executor, [h = std::move(handler), ec] { h(ec, p::Frame{}); });
  }

  void fail(std::error_code ec) {
    open = false;
    shutdown_socket();
    call_timer.cancel();  // no call outlives the connection
    if (pending) complete(ec, {});
  }

  void shutdown_socket() {
    ++connect_generation;
    open = false;
    boost::system::error_code ignored;
    socket.shutdown(tcp::socket::shutdown_both, ignored);
    socket.close(ignored);
    connect_timer.cancel();
    tracker.abandon();
  }

  asio::any_io_executor executor;
  tcp::socket socket;
  asio::steady_timer connect_timer;
  asio::steady_timer call_timer;
  std::uint64_t connect_generation = 0;
  std::uint64_t call_timer_arms = 0;
  bool call_timer_waiting = false;
  bool inline_writes = false;  // the socket is in non-blocking mode
  Clock::time_point call_deadline{};
  bool connect_timed_out = false;
  bool open = false;
  bool writing = false;
  bool answered = true;  // the last request's reply has arrived
  std::uint64_t write_sequence = 0;
  std::uint8_t station_id = p::kAnyStation;
  RawHandler pending;
  TelemetryHandler telemetry;
  p::FrameDecoder decoder;
  p::TransactionTracker tracker;
  std::array<std::uint8_t, 4096> rx{};
  std::array<std::uint8_t, p::kMaxFrameSize> tx{};
  std::uint64_t telemetry_count = 0;
  std::size_t decode_errors = 0;
};

StationClient::StationClient(asio::any_io_executor ex) : impl_(std::make_shared<Impl>(std::move(ex))) {}

StationClient::~StationClient() {
  impl_->pending = nullptr;
  impl_->telemetry = nullptr;
  impl_->shutdown_socket();
  impl_->call_timer.cancel();
}

void StationClient::async_connect(const tcp::endpoint& endpoint, Duration timeout, ConnectHandler handler) {
  impl_->connect(endpoint, timeout, std::move(handler));
}

void StationClient::async_call_raw(p::FunctionCode fn, std::span<const std::uint8_t> payload,
                                   Duration timeout, RawHandler handler) {
  impl_->call(fn, payload, timeout, std::move(handler));
}

void StationClient::set_telemetry_handler(TelemetryHandler handler) {
  impl_->telemetry = std::move(handler);
}
void StationClient::set_station_id(std::uint8_t id) noexcept {
  impl_->station_id = id;
}
void StationClient::close() {
  impl_->fail(ClientError::kNotConnected);
}
bool StationClient::is_open() const noexcept {
  return impl_->open;
}
std::size_t StationClient::stale_replies() const noexcept {
  return impl_->tracker.stale_count();
}
std::size_t StationClient::unknown_replies() const noexcept {
  return impl_->tracker.unknown_count();
}
std::uint64_t StationClient::telemetry_received() const noexcept {
  return impl_->telemetry_count;
}
std::size_t StationClient::decode_errors() const noexcept {
  return impl_->decode_errors;
}

BlockingStationClient::BlockingStationClient() : client_(io_.get_executor()) {}

BlockingStationClient::~BlockingStationClient() = default;

std::error_code BlockingStationClient::connect(const tcp::endpoint& endpoint, Duration timeout) {
  bool done = false;
  std::error_code result;
  client_.async_connect(endpoint, timeout, [&](std::error_code ec) {
    done = true;
    result = ec;
  });
  return wait(done, result);
}

std::error_code BlockingStationClient::wait(const bool& done, std::error_code& result) {
  if (io_.stopped()) io_.restart();
  while (!done) {
    // Every outstanding operation has a deadline timer, so run_one() always returns in time.
    if (io_.run_one() == 0) return ClientError::kNotConnected;
  }
  return result;
}

std::size_t BlockingStationClient::run_for(Duration d) {
  if (io_.stopped()) io_.restart();
  return io_.run_for(d);
}

void BlockingStationClient::close() {
  client_.close();
  if (io_.stopped()) io_.restart();
  io_.poll();
}

}  // namespace hbeam::station
