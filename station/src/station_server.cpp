#include "hbeam/station/station_server.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <array>
#include <cstring>
#include <utility>

#include "hbeam/protocol/frame_decoder.hpp"
#include "hbeam/station/request_dispatcher.hpp"

namespace hbeam::station {

namespace asio = boost::asio;
using tcp = asio::ip::tcp;
using Clock = std::chrono::steady_clock;
using boost::system::error_code;

namespace {

// A normal end of a connection: the peer closed, reset, or we cancelled.
bool is_normal_close(const error_code& ec) {
  return ec == asio::error::eof || ec == asio::error::operation_aborted ||
         ec == asio::error::connection_reset || ec == asio::error::broken_pipe ||
         ec == asio::error::bad_descriptor;
}

Clock::duration wall_period(double station_seconds, double time_scale) {
  return std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double>(station_seconds / time_scale));
}

}  // namespace

std::string station_name(const StationConfig& config) {
  if (config.role == protocol::StationRole::kGripper) {
    return config.id == 0 ? std::string("G") : fmt::format("G{}", config.id);
  }
  return fmt::format("W{}", config.id);
}

class Session;

struct StationServer::Core : std::enable_shared_from_this<StationServer::Core> {
  Core(asio::io_context& io, StationConfig config, Options opts)
      : strand(asio::make_strand(io)),
        options(opts),
        model(std::move(config)),
        name(station_name(model.config())),
        acceptor(strand),
        step_timer(strand),
        step_period(wall_period(model.config().step_dt, model.config().time_scale)) {
    acceptor.open(options.endpoint.protocol());
    acceptor.set_option(tcp::acceptor::reuse_address(true));
    acceptor.bind(options.endpoint);
    acceptor.listen();
    bound = acceptor.local_endpoint();
  }

  void start();
  void stop();
  void accept();
  void arm_step(Clock::time_point at);
  void session_closed(const Session* s);

  asio::strand<asio::io_context::executor_type> strand;
  Options options;
  StationModel model;
  std::string name;
  tcp::acceptor acceptor;
  tcp::endpoint bound;
  asio::steady_timer step_timer;
  Clock::duration step_period;
  Clock::time_point next_step{};
  std::shared_ptr<Session> session;
  bool running = false;
  bool stopped = false;
  std::atomic<std::uint64_t> served{0};
  std::atomic<std::uint64_t> refused{0};
  std::atomic<std::uint64_t> closed{0};
  std::atomic<std::uint64_t> decode_errors{0};
};

// One master connection.
class Session : public std::enable_shared_from_this<Session> {
 public:
  static constexpr std::size_t kOutCapacity = 16 * 1024;

  Session(std::shared_ptr<StationServer::Core> core, tcp::socket socket)
      : core_(std::move(core)),
        socket_(std::move(socket)),
        deadline_timer_(core_->strand),
        telemetry_timer_(core_->strand),
        dispatcher_(core_->model) {}

  void start() {
    error_code ignored;
    socket_.set_option(tcp::no_delay(true), ignored);
    const auto ep = socket_.remote_endpoint(ignored);
    peer_ = fmt::format("{}:{}", ep.address().to_string(), ep.port());
    spdlog::info("station {}: master {} connected", core_->name, peer_);
    read_deadline_ = Clock::now() + core_->options.read_timeout;
    arm_deadline();
    read();
  }

  void close(const char* reason) {
    if (closed_) return;
    closed_ = true;
    spdlog::info("station {}: master {} closed ({})", core_->name, peer_, reason);
    core_->session_closed(this);
    error_code ignored;
    socket_.shutdown(tcp::socket::shutdown_both, ignored);
    socket_.close(ignored);
    deadline_timer_.cancel();
    telemetry_timer_.cancel();
  }

  [[nodiscard]] bool closed() const { return closed_; }

 private:
  void read() {
    socket_.async_read_some(
        asio::buffer(rx_),
        [self = shared_from_this()](const error_code& ec, std::size_t n) { self->on_read(ec, n); });
  }

  void on_read(const error_code& ec, std::size_t n) {
    if (closed_) return;
    if (ec) {
      if (!is_normal_close(ec))
        spdlog::warn("station {}: read from {}: {}", core_->name, peer_, ec.message());
      close(ec == asio::error::eof ? "eof" : "read error");
      return;
    }
    read_deadline_ = Clock::now() + core_->options.read_timeout;
    std::span<const std::uint8_t> rest(rx_.data(), n);
    while (!rest.empty() && !closed_) {
      rest = rest.subspan(decoder_.feed(rest));
      drain_decoder();
    }
    if (!closed_) read();
  }

  void drain_decoder() {
    while (!closed_) {
      const protocol::DecodeResult r = decoder_.next();
      if (r.status == protocol::DecodeStatus::kNeedMore) return;
      if (r.status == protocol::DecodeStatus::kError) {
        core_->decode_errors.fetch_add(1, std::memory_order_relaxed);
        ++consecutive_errors_;
        if (consecutive_errors_ == 1) {
          spdlog::warn("station {}: framing error from {}: {} (skipped {} bytes)", core_->name, peer_,
                       protocol::to_string(r.error), r.consumed);
        }
        if (consecutive_errors_ >= core_->options.max_consecutive_decode_errors) {
          close("too many framing errors");
        }
        continue;
      }
      consecutive_errors_ = 0;
      const std::uint16_t rate_before = dispatcher_.telemetry_rate_hz();
      const std::size_t len = dispatcher_.handle(r.frame, scratch_);
      if (len > 0) enqueue(std::span<const std::uint8_t>(scratch_.data(), len), false);
      if (dispatcher_.telemetry_rate_hz() != rate_before) restart_telemetry();
    }
  }

  // Appends a frame to the outbound buffer; a droppable frame (telemetry) is dropped when it is full,
  // a reply that does not fit means the master is not reading: drop the master.
  void enqueue(std::span<const std::uint8_t> frame, bool droppable) {
    std::size_t& fill = sizes_[filling_];
    if (kOutCapacity - fill < frame.size()) {
      if (droppable) {
        ++telemetry_dropped_;
        return;
      }
      close("outbound buffer full");
      return;
    }
    std::memcpy(bufs_[filling_].data() + fill, frame.data(), frame.size());
    fill += frame.size();
    if (!writing_) write();
  }

  void write() {
    const std::size_t w = filling_;
    filling_ ^= 1U;
    writing_ = true;
    write_deadline_ = Clock::now() + core_->options.write_timeout;
    // Re-arm only for an earlier deadline: a wake-up for an older one re-arms anyway, and a cancel
    // here would queue a handler and a timer system call right behind every reply.
    if (write_deadline_ < deadline_timer_.expiry()) deadline_timer_.cancel();
    asio::async_write(
        socket_, asio::buffer(bufs_[w].data(), sizes_[w]),
        [self = shared_from_this(), w](const error_code& ec, std::size_t) { self->on_write(ec, w); });
  }

  void on_write(const error_code& ec, std::size_t w) {
    sizes_[w] = 0;
    writing_ = false;
    write_deadline_ = Clock::time_point::max();
    if (closed_) return;
    if (ec) {
      if (!is_normal_close(ec)) spdlog::warn("station {}: write to {}: {}", core_->name, peer_, ec.message());
      close("write error");
      return;
    }
    if (sizes_[filling_] > 0) write();
  }

  // One timer enforces both deadlines: it sleeps until the earlier one and re-checks on every wake-up.
  void arm_deadline() {
    deadline_timer_.expires_at(std::min(read_deadline_, write_deadline_));
    deadline_timer_.async_wait([self = shared_from_this()](const error_code&) {
      if (self->closed_) return;
      const auto now = Clock::now();
      if (now >= self->read_deadline_) {
        self->close("read timeout");
      } else if (now >= self->write_deadline_) {
        self->close("write timeout");
      } else {
        self->arm_deadline();
      }
    });
  }

  void restart_telemetry() {
    ++telemetry_generation_;
    telemetry_timer_.cancel();
    const std::uint16_t rate = dispatcher_.telemetry_rate_hz();
    if (rate == 0) return;
    telemetry_period_ = wall_period(1.0 / rate, core_->model.config().time_scale);
    next_telemetry_ = Clock::now();
    arm_telemetry(telemetry_generation_);
  }

  void arm_telemetry(std::uint64_t generation) {
    telemetry_timer_.expires_at(next_telemetry_);
    telemetry_timer_.async_wait([self = shared_from_this(), generation](const error_code& ec) {
      if (ec || self->closed_ || generation != self->telemetry_generation_) return;
      const std::size_t len = self->dispatcher_.encode_telemetry(self->scratch_);
      self->enqueue(std::span<const std::uint8_t>(self->scratch_.data(), len), true);
      if (self->closed_) return;
      self->next_telemetry_ += self->telemetry_period_;
      const auto now = Clock::now();
      if (self->next_telemetry_ + 4 * self->telemetry_period_ < now)
        self->next_telemetry_ = now;  // far behind
      self->arm_telemetry(generation);
    });
  }

  std::shared_ptr<StationServer::Core> core_;
  tcp::socket socket_;
  asio::steady_timer deadline_timer_;
  asio::steady_timer telemetry_timer_;
  RequestDispatcher dispatcher_;
  protocol::FrameDecoder decoder_;
  std::array<std::uint8_t, 4096> rx_{};
  std::array<std::uint8_t, protocol::kMaxFrameSize> scratch_{};
  std::array<std::array<std::uint8_t, kOutCapacity>, 2> bufs_{};
  std::array<std::size_t, 2> sizes_{0, 0};
  std::size_t filling_ = 0;
  bool writing_ = false;
  bool closed_ = false;
  std::string peer_;
  std::size_t consecutive_errors_ = 0;
  std::uint64_t telemetry_dropped_ = 0;
  std::uint64_t telemetry_generation_ = 0;
  Clock::duration telemetry_period_{};
  Clock::time_point next_telemetry_{};
  Clock::time_point read_deadline_ = Clock::time_point::max();
  Clock::time_point write_deadline_ = Clock::time_point::max();
};

void StationServer::Core::start() {
  if (running || stopped) return;
  running = true;
  const tcp::endpoint& ep = bound;
  spdlog::info("station {}: {} id {} listening on {}:{} (time scale {})", name,
               protocol::to_string(model.config().role), model.config().id, ep.address().to_string(),
               ep.port(), model.config().time_scale);
  accept();
  next_step = Clock::now() + step_period;
  arm_step(next_step);
}

void StationServer::Core::stop() {
  if (stopped) return;
  stopped = true;
  running = false;
  error_code ignored;
  acceptor.close(ignored);
  step_timer.cancel();
  if (const std::shared_ptr<Session> s = session)
    s->close("server stopped");  // a copy: close() resets session
  session.reset();
}

void StationServer::Core::accept() {
  acceptor.async_accept(asio::any_io_executor(strand),
                        [self = shared_from_this()](const error_code& ec, tcp::socket socket) {
                          if (self->stopped) return;
                          if (ec) {
                            if (ec == asio::error::operation_aborted) return;
                            spdlog::warn("station {}: accept: {}", self->name, ec.message());
                          } else if (self->session && !self->session->closed()) {
                            self->refused.fetch_add(1, std::memory_order_relaxed);
                            spdlog::warn("station {}: refusing a second master (one at a time)", self->name);
                            error_code ignored;
                            socket.shutdown(tcp::socket::shutdown_both, ignored);
                            socket.close(ignored);
                          } else {
                            self->served.fetch_add(1, std::memory_order_relaxed);
                            self->session = std::make_shared<Session>(self, std::move(socket));
                            self->session->start();
                          }
                          self->accept();
                        });
}

void StationServer::Core::arm_step(Clock::time_point at) {
  step_timer.expires_at(at);
  step_timer.async_wait([self = shared_from_this()](const error_code& ec) {
    if (ec || self->stopped) return;
    const auto now = Clock::now();
    // A whole period late, the station itself stalled (this emulator shares the master's machine):
    // the watchdog does not blame the master for it.
    self->model.step(now - self->next_step >= self->step_period ? StepTiming::kCatchUp : StepTiming::kOnTime);
    self->next_step += self->step_period;
    // Late by more than a few steps (a stalled process): resume from now rather than burst.
    if (self->next_step + 4 * self->step_period < now) self->next_step = now;
    self->arm_step(self->next_step);
  });
}

void StationServer::Core::session_closed(const Session* s) {
  closed.fetch_add(1, std::memory_order_relaxed);
  if (session.get() == s) session.reset();
}

StationServer::StationServer(asio::io_context& io, StationConfig config, Options options)
    : core_(std::make_shared<Core>(io, std::move(config), options)) {}

StationServer::StationServer(asio::io_context& io, StationConfig config, tcp::endpoint endpoint)
    : StationServer(io, std::move(config), Options{endpoint}) {}

StationServer::~StationServer() {
  core_->stop();
}

void StationServer::start() {
  asio::dispatch(core_->strand, [core = core_] { core->start(); });
}

void StationServer::stop() {
  asio::dispatch(core_->strand, [core = core_] { core->stop(); });
}

tcp::endpoint StationServer::local_endpoint() const {
  return core_->bound;
}

StationModel& StationServer::model() noexcept {
  return core_->model;
}
const std::string& StationServer::name() const noexcept {
  return core_->name;
}
std::uint64_t StationServer::sessions_served() const noexcept {
  return core_->served.load();
}
std::uint64_t StationServer::sessions_refused() const noexcept {
  return core_->refused.load();
}
std::uint64_t StationServer::sessions_closed() const noexcept {
  return core_->closed.load();
}
std::uint64_t StationServer::decode_errors() const noexcept {
  return core_->decode_errors.load();
}

}  // namespace hbeam::station
