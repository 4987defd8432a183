#include "fault_proxy.hpp"  // first: Asio headers

#include <algorithm>
#include <array>
#include <atomic>
#include <deque>
#include <future>
#include <mutex>
#include <optional>
#include <set>
#include <span>
#include <string>
#include <vector>

#include "hbeam/protocol/frame.hpp"

namespace hbeam::daemon::test {

namespace asio = boost::asio;
using asio::ip::tcp;
using Clock = std::chrono::steady_clock;

namespace {

constexpr std::size_t kChunk = 16384;
constexpr std::chrono::milliseconds kConnectTimeout{1000};
constexpr std::chrono::seconds kCommandTimeout{2};

/// The faults of one direction.
struct Settings {
  std::chrono::milliseconds delay{0};
  bool drop = false;
  bool duplicate = false;
  std::size_t corrupt = 0;  // chunks still to corrupt
  std::size_t reorder = 0;  // chunk pairs still to swap
  std::chrono::milliseconds reorder_window{FaultProxy::kReorderWindow};
  bool cut_armed = false;
  std::uint8_t cut_function = 0;
};

/// Counters of one direction, written on the io thread, read from any thread.
struct AtomicCounters {
  std::atomic<std::uint64_t> bytes_in{0};
  std::atomic<std::uint64_t> chunks_in{0};
  std::atomic<std::uint64_t> bytes_out{0};
  std::atomic<std::uint64_t> chunks_out{0};
  std::atomic<std::uint64_t> bytes_dropped{0};
  std::atomic<std::uint64_t> chunks_duplicated{0};
  std::atomic<std::uint64_t> bytes_corrupted{0};
  std::atomic<std::uint64_t> chunks_delayed{0};
  std::atomic<std::uint64_t> chunks_held{0};
  std::atomic<std::uint64_t> chunks_reordered{0};
  std::atomic<std::uint64_t> frames_out{0};
  std::atomic<std::uint64_t> frame_errors_out{0};
  std::array<std::atomic<std::uint64_t>, 256> by_function{};
};

class Session;

std::size_t dir_index(Direction d) noexcept { return static_cast<std::size_t>(d); }

}  // namespace

struct FaultProxy::Core : std::enable_shared_from_this<FaultProxy::Core> {
  Core(asio::io_context& io, tcp::endpoint t) : acceptor(io), target(std::move(t)) {}
  void accept();
  void cut_all();
  void kick_all();

  tcp::acceptor acceptor;
  tcp::endpoint target;
  std::mutex mutex;  // guards settings
  std::array<Settings, 2> settings{};
  std::atomic<bool> stalled{false};
  std::atomic<bool> refusing{false};
  std::array<AtomicCounters, 2> counters{};
  std::atomic<std::uint64_t> accepted{0};
  std::atomic<std::uint64_t> refused{0};
  std::atomic<std::uint64_t> cuts{0};
  std::atomic<std::size_t> open{0};
  std::mutex log_mutex;  // guards frame_log
  std::array<std::vector<FaultProxy::FrameRecord>, 2> frame_log{};
  std::array<std::atomic<std::uint64_t>, 2> frame_log_dropped{};
  std::set<std::shared_ptr<Session>> sessions;  // io thread only
  bool stopped = false;                         // io thread only
};

namespace {

/// One proxied connection: the client's socket, the target's, and a pipe each way.
class Session : public std::enable_shared_from_this<Session> {
 public:
  Session(tcp::socket client, std::shared_ptr<FaultProxy::Core> core)
      : client_(std::move(client)),
        target_(client_.get_executor()),
        connect_timer_(client_.get_executor()),
        core_(std::move(core)),
        id_(core_->accepted.load() + 1),
        pipes_{Pipe(client_.get_executor()), Pipe(client_.get_executor())} {}

  void start() {
    connect_timer_.expires_after(kConnectTimeout);
    connect_timer_.async_wait([self = shared_from_this()](const boost::system::error_code& ec) {
      if (!ec && !self->connected_) self->close();
    });
    target_.async_connect(core_->target, [self = shared_from_this()](const boost::system::error_code& ec) {
      self->connect_timer_.cancel();
      if (self->closed_) return;
      if (ec) {
        ++self->core_->refused;
        return self->close();
      }
      self->connected_ = true;
      boost::system::error_code ignored;
      self->client_.set_option(tcp::no_delay(true), ignored);
      self->target_.set_option(tcp::no_delay(true), ignored);
      self->kick();
    });
  }

  /// Reads and writes again where they paused (after a stall, a pass, a drained queue).
  void kick() {
    if (closed_ || !connected_) return;
    for (Direction d : {Direction::kToTarget, Direction::kToClient}) {
      read(d);
      write(d);
    }
  }

  /// Lets delayed chunks go now (pass()).
  void release_all() {
    const auto now = Clock::now();
    for (auto& p : pipes_) {
      for (auto& item : p.queue) item.release = now;
      p.timer.cancel();
    }
    for (Direction d : {Direction::kToTarget, Direction::kToClient}) release_held(d);
  }

  void close() {
    if (closed_) return;
    closed_ = true;
    boost::system::error_code ignored;
    for (tcp::socket* s : {&client_, &target_}) {
      s->shutdown(tcp::socket::shutdown_both, ignored);
      s->close(ignored);
    }
    connect_timer_.cancel();
    for (auto& p : pipes_) {
      p.timer.cancel();
      p.hold_timer.cancel();
    }
    if (core_->sessions.erase(shared_from_this()) > 0) --core_->open;
  }

 private:
  struct Item {
    Clock::time_point release;
    std::string bytes;
    Clock::time_point read_at;  // when the chunk was read from its sender
  };
  struct Pipe {
    explicit Pipe(const asio::any_io_executor& ex) : timer(ex), hold_timer(ex) {}
    std::array<char, kChunk> rx{};
    std::deque<Item> queue;
    std::size_t queued = 0;
    bool reading = false;
    bool writing = false;  // a write or its delay timer is pending
    asio::steady_timer timer;
    std::optional<Item> held;          // reorder(): waits for the next chunk to overtake it
    asio::steady_timer hold_timer;     // sends the held chunk alone when none follows in time
    std::vector<std::uint8_t> decode;  // bytes written, for counting frames
  };

  tcp::socket& from(Direction d) { return d == Direction::kToTarget ? client_ : target_; }
  tcp::socket& to(Direction d) { return d == Direction::kToTarget ? target_ : client_; }

  void read(Direction d) {
    Pipe& p = pipes_[dir_index(d)];
    if (closed_ || p.reading || p.queued >= FaultProxy::kMaxQueuedBytes) return;
    p.reading = true;
    from(d).async_read_some(asio::buffer(p.rx),
                            [self = shared_from_this(), d](const boost::system::error_code& ec, std::size_t n) {
                              self->pipes_[dir_index(d)].reading = false;
                              if (self->closed_) return;
                              if (ec) return self->close();  // eof, reset: the whole connection goes
                              self->on_chunk(d, n);
                              self->read(d);
                              self->write(d);
                            });
  }

  void on_chunk(Direction d, std::size_t n) {
    Pipe& p = pipes_[dir_index(d)];
    AtomicCounters& c = core_->counters[dir_index(d)];
    c.bytes_in += n;
    ++c.chunks_in;
    Settings s;
    bool hold = false;
    {
      std::lock_guard lock(core_->mutex);
      Settings& live = core_->settings[dir_index(d)];
      s = live;
      if (live.corrupt > 0) --live.corrupt;
      hold = live.reorder > 0 && !p.held && !s.drop;
      if (hold) --live.reorder;
    }
    if (s.drop) {
      c.bytes_dropped += n;
      return;
    }
    std::string chunk(p.rx.data(), n);
    if (s.corrupt > 0 && n > 0) {
      chunk[n / 2] = static_cast<char>(chunk[n / 2] ^ 0x5A);
      ++c.bytes_corrupted;
    }
    const auto read_at = Clock::now();
    auto release = read_at + s.delay;
    if (s.delay.count() > 0) ++c.chunks_delayed;
    if (!p.queue.empty()) release = std::max(release, p.queue.back().release);  // order is kept
    const int copies = s.duplicate ? 2 : 1;
    if (s.duplicate) ++c.chunks_duplicated;
    if (hold) {
      ++c.chunks_held;
      p.queued += chunk.size();
      p.held = Item{release, std::move(chunk), read_at};
      p.hold_timer.expires_after(s.reorder_window);
      p.hold_timer.async_wait([self = shared_from_this(), d](const boost::system::error_code& ec) {
        if (ec || self->closed_) return;  // cancelled: the chunk was swapped, released or closed
        self->release_held(d);
        self->write(d);
      });
      return;
    }
    for (int k = 0; k < copies; ++k) {
      p.queued += chunk.size();
      p.queue.push_back({release, chunk, read_at});
    }
    if (p.held) {  // this chunk overtook the held one, which now follows it
      ++c.chunks_reordered;
      p.hold_timer.cancel();
      release_held(d);
    }
  }

  /// Queues the chunk reorder() holds, if any (its bytes are already counted in queued).
  void release_held(Direction d) {
    Pipe& p = pipes_[dir_index(d)];
    if (!p.held) return;
    Item item = std::move(*p.held);
    p.held.reset();
    if (!p.queue.empty()) item.release = std::max(item.release, p.queue.back().release);
    p.queue.push_back(std::move(item));
  }

  void write(Direction d) {
    Pipe& p = pipes_[dir_index(d)];
    if (closed_ || p.writing || p.queue.empty() || core_->stalled.load()) return;
    p.writing = true;
    if (p.queue.front().release > Clock::now()) {
      p.timer.expires_at(p.queue.front().release);
      p.timer.async_wait([self = shared_from_this(), d](const boost::system::error_code&) {
        self->pipes_[dir_index(d)].writing = false;
        if (!self->closed_) self->write(d);  // also after a cancel: pass() released the queue
      });
      return;
    }
    asio::async_write(to(d), asio::buffer(p.queue.front().bytes),
                      [self = shared_from_this(), d](const boost::system::error_code& ec, std::size_t n) {
                        Pipe& pp = self->pipes_[dir_index(d)];
                        pp.writing = false;
                        if (self->closed_) return;
                        if (ec) return self->close();
                        AtomicCounters& c = self->core_->counters[dir_index(d)];
                        c.bytes_out += n;
                        ++c.chunks_out;
                        const std::string bytes = std::move(pp.queue.front().bytes);
                        const auto read_at = pp.queue.front().read_at;
                        pp.queue.pop_front();
                        pp.queued -= bytes.size();
                        if (self->count_frames(d, bytes, read_at)) return self->core_->cut_all();
                        self->read(d);  // it may have paused on a full queue
                        self->write(d);
                      });
  }

  /// Counts and logs the frames in what was written; true when an armed cut fired.
  bool count_frames(Direction d, const std::string& bytes, Clock::time_point read_at) {
    Pipe& p = pipes_[dir_index(d)];
    AtomicCounters& c = core_->counters[dir_index(d)];
    const auto written_at = Clock::now();
    for (char ch : bytes) p.decode.push_back(static_cast<std::uint8_t>(ch));
    bool cut = false;
    std::size_t head = 0;
    while (head < p.decode.size()) {
      const auto r = protocol::decode_frame(std::span<const std::uint8_t>(p.decode).subspan(head));
      if (r.status == protocol::DecodeStatus::kNeedMore) break;
      if (r.status == protocol::DecodeStatus::kFrame) {
        ++c.frames_out;
        const auto fn = static_cast<std::uint8_t>(r.frame.header.function);
        ++c.by_function[fn];
        log_frame(d, {read_at, written_at, fn, id_});
        std::lock_guard lock(core_->mutex);
        Settings& s = core_->settings[dir_index(d)];
        if (s.cut_armed && s.cut_function == fn) {
          s.cut_armed = false;
          cut = true;
        }
      } else {
        ++c.frame_errors_out;
      }
      head += std::max<std::size_t>(r.consumed, 1);
    }
    p.decode.erase(p.decode.begin(), p.decode.begin() + static_cast<std::ptrdiff_t>(std::min(head, p.decode.size())));
    return cut;
  }

  void log_frame(Direction d, const FaultProxy::FrameRecord& r) {
    std::lock_guard lock(core_->log_mutex);
    auto& log = core_->frame_log[dir_index(d)];
    if (log.size() >= FaultProxy::kMaxFrameLog) {
      ++core_->frame_log_dropped[dir_index(d)];
      return;
    }
    log.push_back(r);
  }

  tcp::socket client_;
  tcp::socket target_;
  asio::steady_timer connect_timer_;
  std::shared_ptr<FaultProxy::Core> core_;
  std::uint64_t id_;  // 1, 2, ... in accept order
  std::array<Pipe, 2> pipes_;
  bool connected_ = false;
  bool closed_ = false;
};

}  // namespace

void FaultProxy::Core::accept() {
  acceptor.async_accept([self = shared_from_this()](const boost::system::error_code& ec, tcp::socket socket) {
    if (self->stopped || ec == asio::error::operation_aborted) return;
    if (!ec) {
      if (self->refusing.load() || self->sessions.size() >= kMaxConnections) {
        boost::system::error_code ignored;
        socket.close(ignored);
        ++self->refused;
      } else {
        auto s = std::make_shared<Session>(std::move(socket), self);
        self->sessions.insert(s);
        ++self->open;
        ++self->accepted;
        s->start();
      }
    }
    self->accept();
  });
}

void FaultProxy::Core::cut_all() {
  const auto copy = sessions;
  for (const auto& s : copy) {
    s->close();
    ++cuts;
  }
}

void FaultProxy::Core::kick_all() {
  const auto copy = sessions;
  for (const auto& s : copy) s->kick();
}

FaultProxy::FaultProxy(tcp::endpoint target)
    : io_(std::make_unique<asio::io_context>()), core_(std::make_shared<Core>(*io_, std::move(target))) {
  const tcp::endpoint listen(asio::ip::make_address_v4("127.0.0.1"), 0);
  core_->acceptor.open(listen.protocol());
  core_->acceptor.set_option(tcp::acceptor::reuse_address(true));
  core_->acceptor.bind(listen);
  core_->acceptor.listen();
  port_ = core_->acceptor.local_endpoint().port();
  core_->accept();
  thread_ = std::thread([io = io_.get()] { io->run(); });
}

FaultProxy::~FaultProxy() {
  // Everything closes on the io thread; run() then returns as the aborted handlers drain.
  asio::post(*io_, [core = core_] {
    core->stopped = true;
    boost::system::error_code ignored;
    core->acceptor.close(ignored);
    core->stalled = false;
    const auto copy = core->sessions;
    for (const auto& s : copy) s->close();
  });
  if (thread_.joinable()) thread_.join();
}

void FaultProxy::pass() {
  {
    std::lock_guard lock(core_->mutex);
    core_->settings = {};
  }
  core_->stalled = false;
  core_->refusing = false;
  asio::post(*io_, [core = core_] {
    for (const auto& s : core->sessions) s->release_all();
    core->kick_all();
  });
}

void FaultProxy::delay(Direction d, std::chrono::milliseconds ms) {
  std::lock_guard lock(core_->mutex);
  core_->settings[dir_index(d)].delay = ms;
}

void FaultProxy::drop(Direction d, bool on) {
  std::lock_guard lock(core_->mutex);
  core_->settings[dir_index(d)].drop = on;
}

void FaultProxy::duplicate(Direction d, bool on) {
  std::lock_guard lock(core_->mutex);
  core_->settings[dir_index(d)].duplicate = on;
}

void FaultProxy::reorder(Direction d, std::size_t n, std::chrono::milliseconds window) {
  std::lock_guard lock(core_->mutex);
  core_->settings[dir_index(d)].reorder = n;
  core_->settings[dir_index(d)].reorder_window = window;
}

void FaultProxy::corrupt(Direction d, std::size_t n) {
  std::lock_guard lock(core_->mutex);
  core_->settings[dir_index(d)].corrupt = n;
}

void FaultProxy::stall(bool on) {
  core_->stalled = on;
  if (!on) asio::post(*io_, [core = core_] { core->kick_all(); });
}

void FaultProxy::cut() {
  // Waits (bounded) so that what the caller does next happens after the cut.
  auto done = std::make_shared<std::promise<void>>();
  auto fut = done->get_future();
  asio::post(*io_, [core = core_, done] {
    core->cut_all();
    done->set_value();
  });
  (void)fut.wait_for(kCommandTimeout);
}

void FaultProxy::refuse(bool on) { core_->refusing = on; }

void FaultProxy::cut_after_frame(Direction d, std::uint8_t function) {
  std::lock_guard lock(core_->mutex);
  core_->settings[dir_index(d)].cut_armed = true;
  core_->settings[dir_index(d)].cut_function = function;
}

FaultProxy::Counters FaultProxy::counters(Direction d) const {
  const AtomicCounters& c = core_->counters[dir_index(d)];
  return {c.bytes_in.load(),          c.chunks_in.load(),       c.bytes_out.load(),
          c.chunks_out.load(),        c.bytes_dropped.load(),   c.chunks_duplicated.load(),
          c.bytes_corrupted.load(),   c.chunks_delayed.load(),  c.chunks_held.load(),
          c.chunks_reordered.load(),
          c.frames_out.load(),        c.frame_errors_out.load()};
}

std::uint64_t FaultProxy::frames(Direction d, std::uint8_t function) const {
  return core_->counters[dir_index(d)].by_function[function].load();
}

std::vector<FaultProxy::FrameRecord> FaultProxy::take_frame_log(Direction d) {
  std::vector<FrameRecord> out;
  std::lock_guard lock(core_->log_mutex);
  out.swap(core_->frame_log[dir_index(d)]);
  return out;
}

std::uint64_t FaultProxy::frame_log_dropped(Direction d) const { return core_->frame_log_dropped[dir_index(d)].load(); }

std::uint64_t FaultProxy::accepted() const noexcept { return core_->accepted.load(); }
std::uint64_t FaultProxy::refused() const noexcept { return core_->refused.load(); }
std::uint64_t FaultProxy::cuts() const noexcept { return core_->cuts.load(); }
std::size_t FaultProxy::open() const noexcept { return core_->open.load(); }

}  // namespace hbeam::daemon::test
