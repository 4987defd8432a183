// The station over real loopback TCP (127.0.0.1, ephemeral ports). Every wait is bounded by a
// deadline; nothing asserts on how long anything took.

#include "hbeam/station/station_server.hpp"

#include <gtest/gtest.h>

#include <array>
#include <chrono>
#include <future>
#include <memory>
#include <random>
#include <thread>
#include <vector>

#include "hbeam/protocol/frame_decoder.hpp"
#include "hbeam/protocol/messages.hpp"
#include "hbeam/station/station_client.hpp"

namespace hbeam::station {
namespace {

namespace asio = boost::asio;
namespace p = hbeam::protocol;
using tcp = asio::ip::tcp;
using namespace std::chrono_literals;

constexpr auto kTimeout = 5s;

// A server running on its own io_context thread.
class LiveStation {
 public:
  explicit LiveStation(StationConfig config) {
    server_ = std::make_unique<StationServer>(io_, std::move(config), StationServer::Options{});
    server_->start();
    thread_ = std::thread([this] { io_.run(); });
  }
  ~LiveStation() {
    io_.stop();
    thread_.join();
    server_.reset();
  }
  LiveStation(const LiveStation&) = delete;
  LiveStation& operator=(const LiveStation&) = delete;

  [[nodiscard]] tcp::endpoint endpoint() const { return server_->local_endpoint(); }
  [[nodiscard]] StationServer& server() { return *server_; }
  /// Blocks the station's thread for d, as a busy machine's scheduler can.
  void stall(std::chrono::milliseconds d) {
    asio::post(io_, [d] { std::this_thread::sleep_for(d); });
  }
  /// The model's catch-up steps, read on the station's thread.
  [[nodiscard]] std::uint64_t catch_up_steps() {
    std::promise<std::uint64_t> n;
    asio::post(io_, [&] { n.set_value(server_->model().catch_up_steps()); });
    return n.get_future().get();
  }

 private:
  asio::io_context io_;
  std::unique_ptr<StationServer> server_;
  std::thread thread_;
};

StationConfig fast_gripper(std::chrono::milliseconds watchdog = 5000ms) {
  StationConfig c = StationConfig::defaults(p::StationRole::kGripper, 0);
  c.time_scale = 10.0;  // a 0.1 s step every 10 ms
  c.watchdog = watchdog;
  return c;
}

void make_operational(BlockingStationClient& c) {
  p::TransitionReply t;
  ASSERT_FALSE(c.call(p::SetStateRequest{p::StationState::kSafe}, t, kTimeout));
  ASSERT_FALSE(c.call(p::SetStateRequest{p::StationState::kOperational}, t, kTimeout));
  ASSERT_EQ(t.state, p::StationState::kOperational);
}

TEST(StationServer, BindsAnEphemeralPort) {
  LiveStation s(fast_gripper());
  EXPECT_NE(s.endpoint().port(), 0);
  EXPECT_EQ(s.endpoint().address().to_string(), "127.0.0.1");
  EXPECT_EQ(s.server().name(), "G");
}

TEST(StationServer, AnswersAndMovesOverLoopback) {
  LiveStation s(fast_gripper());
  BlockingStationClient c;
  ASSERT_FALSE(c.connect(s.endpoint(), kTimeout));
  p::IdentifyReply id;
  ASSERT_FALSE(c.call(p::IdentifyRequest{}, id, kTimeout));
  EXPECT_EQ(id.role, p::StationRole::kGripper);
  EXPECT_EQ(id.vmax, 2.0);

  p::MoveBaseReply mv;
  EXPECT_EQ(c.call(p::MoveBaseRequest{1.0, 2.0}, mv, kTimeout), p::ExceptionCode::kWrongState);  // INIT
  make_operational(c);
  ASSERT_FALSE(c.call(p::MoveBaseRequest{1.0, 2.0}, mv, kTimeout));
  EXPECT_EQ(mv.speed, 2.0);

  p::StateReply st;
  const auto deadline = std::chrono::steady_clock::now() + 20s;
  do {
    ASSERT_FALSE(c.call(p::ReadStateRequest{}, st, kTimeout));
    c.run_for(2ms);
  } while (st.base_y != 1.0 && std::chrono::steady_clock::now() < deadline);
  EXPECT_EQ(st.base_y, 1.0);
  EXPECT_EQ(st.state, p::StationState::kOperational);
  EXPECT_GE(st.station_time_us, 500'000U);  // at least the 5 steps the move takes
  EXPECT_EQ(c.client().stale_replies(), 0U);
}

TEST(StationServer, StreamsTelemetry) {
  LiveStation s(fast_gripper());
  BlockingStationClient c;
  ASSERT_FALSE(c.connect(s.endpoint(), kTimeout));
  std::vector<p::TelemetryEvent> events;
  c.client().set_telemetry_handler([&](const p::TelemetryEvent& e) { events.push_back(e); });
  p::SubscribeTelemetryReply sub;
  ASSERT_FALSE(c.call(p::SubscribeTelemetryRequest{50}, sub, kTimeout));
  EXPECT_EQ(sub.rate_hz, 50);
  const auto deadline = std::chrono::steady_clock::now() + 20s;
  while (events.size() < 5 && std::chrono::steady_clock::now() < deadline) c.run_for(10ms);
  ASSERT_GE(events.size(), 5U);
  for (std::size_t i = 0; i < events.size(); ++i) {
    EXPECT_EQ(events[i].sequence, i);
    if (i > 0) {
      EXPECT_GE(events[i].station_time_us, events[i - 1].station_time_us);
    }
    EXPECT_EQ(events[i].base_y, 0.0);
  }
  ASSERT_FALSE(c.call(p::SubscribeTelemetryRequest{0}, sub, kTimeout));
}

TEST(StationServer, WatchdogDropsASilentMasterToSafe) {
  LiveStation s(fast_gripper(300ms));  // 3 steps = 30 ms of wall time at scale 10
  BlockingStationClient c;
  ASSERT_FALSE(c.connect(s.endpoint(), kTimeout));
  make_operational(c);
  p::MoveBaseReply mv;
  ASSERT_FALSE(c.call(p::MoveBaseRequest{8.0, 2.0}, mv, kTimeout));
  std::this_thread::sleep_for(1s);  // 100 steps of silence; the full move would take 40
  p::StateReply st;
  ASSERT_FALSE(c.call(p::ReadStateRequest{}, st, kTimeout));
  EXPECT_EQ(st.state, p::StationState::kSafe);
  EXPECT_EQ(st.base_velocity, 0.0);
  // Two steps of motion after the last frame, then the trip: 0.4 m.
  EXPECT_NEAR(st.base_y, 0.4, 1e-9);
  EXPECT_EQ(st.target_y, st.base_y);
}

TEST(StationServer, ItsOwnStallIsNotTheMastersSilence) {
  // Real time (scale 1): 100 ms steps, the watchdog 3 of them. The station's thread stalls for 4.5
  // steps while the master asks every 20 ms; then it runs the steps it owes back to back, after one
  // frame. Counted as silence they would trip the watchdog.
  StationConfig config = fast_gripper(300ms);
  config.time_scale = 1.0;
  LiveStation s(config);
  BlockingStationClient c;
  ASSERT_FALSE(c.connect(s.endpoint(), kTimeout));
  make_operational(c);
  p::StateReply st;
  for (int i = 0; i < 60; ++i) {
    if (i == 10) s.stall(450ms);
    ASSERT_FALSE(c.call(p::ReadStateRequest{}, st, kTimeout));
    ASSERT_EQ(st.state, p::StationState::kOperational) << "read " << i;
    c.run_for(20ms);
  }
  EXPECT_GE(s.catch_up_steps(), 3U);
}

TEST(StationServer, RefusesASecondMaster) {
  LiveStation s(fast_gripper());
  BlockingStationClient a;
  ASSERT_FALSE(a.connect(s.endpoint(), kTimeout));
  p::HeartbeatReply hb;
  ASSERT_FALSE(a.call(p::HeartbeatRequest{}, hb, kTimeout));

  BlockingStationClient b;
  ASSERT_FALSE(b.connect(s.endpoint(), kTimeout));  // TCP accepts, then the station closes it
  p::IdentifyReply id;
  const std::error_code ec = b.call(p::IdentifyRequest{}, id, kTimeout);
  EXPECT_TRUE(ec);
  EXPECT_NE(ec, ClientError::kTimedOut);
  EXPECT_EQ(s.server().sessions_refused(), 1U);

  ASSERT_FALSE(a.call(p::HeartbeatRequest{}, hb, kTimeout));  // the first master is unaffected
  // Once the first master leaves, the next one is served.
  a.close();
  const auto deadline = std::chrono::steady_clock::now() + 20s;
  while (s.server().sessions_closed() < 1 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(5ms);
  }
  BlockingStationClient next;
  ASSERT_FALSE(next.connect(s.endpoint(), kTimeout));
  ASSERT_FALSE(next.call(p::IdentifyRequest{}, id, kTimeout));
  EXPECT_EQ(id.station_id, 0);
}

// Writes bytes on a raw socket, then reads until the peer closes or the deadline passes.
// Returns true if the peer closed (eof or reset).
bool send_and_wait_for_close(tcp::endpoint ep, std::span<const std::uint8_t> bytes,
                             std::vector<std::uint8_t>* rx) {
  asio::io_context io;
  tcp::socket sock(io);
  sock.connect(ep);
  bool closed = false;
  asio::async_write(sock, asio::buffer(bytes.data(), bytes.size()),
                    [](const boost::system::error_code&, std::size_t) {});  // may be cut short by a reset
  std::array<std::uint8_t, 4096> buf{};
  std::function<void()> read = [&] {
    sock.async_read_some(asio::buffer(buf), [&](const boost::system::error_code& ec, std::size_t n) {
      if (ec) {
        closed = true;
        return;
      }
      if (rx) rx->insert(rx->end(), buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(n));
      read();
    });
  };
  read();
  const auto deadline = std::chrono::steady_clock::now() + 20s;
  while (!closed && std::chrono::steady_clock::now() < deadline) io.run_for(10ms);
  return closed;
}

TEST(StationServer, SurvivesGarbageAndServesTheNextClient) {
  LiveStation s(fast_gripper());
  std::mt19937 rng(42);
  std::uniform_int_distribution<int> byte(0, 255);
  std::vector<std::uint8_t> garbage(64 * 1024);
  for (auto& b : garbage) b = static_cast<std::uint8_t>(byte(rng));

  EXPECT_TRUE(send_and_wait_for_close(s.endpoint(), garbage, nullptr))
      << "the garbage client was not dropped";
  EXPECT_GE(s.server().decode_errors(), 8U);

  BlockingStationClient c;
  ASSERT_FALSE(c.connect(s.endpoint(), kTimeout));
  p::IdentifyReply id;
  ASSERT_FALSE(c.call(p::IdentifyRequest{}, id, kTimeout));
  EXPECT_EQ(id.role, p::StationRole::kGripper);
  EXPECT_EQ(s.server().sessions_served(), 2U);
}

TEST(StationServer, ResynchronisesAfterAFewBadBytes) {
  LiveStation s(fast_gripper());
  asio::io_context io;
  tcp::socket sock(io);
  sock.connect(s.endpoint());
  std::vector<std::uint8_t> out{0x00, 0x01, 0x02, 0x48, 0x00, 0x99};  // one framing error, then a request
  std::array<std::uint8_t, p::kMaxFrameSize> frame{};
  const std::size_t n = p::encode_request(77, 0, p::ReadStateRequest{}, frame);
  out.insert(out.end(), frame.begin(), frame.begin() + static_cast<std::ptrdiff_t>(n));
  asio::write(sock, asio::buffer(out));

  p::FrameDecoder dec;
  std::optional<p::FrameHeader> header;
  std::array<std::uint8_t, 512> buf{};
  bool done = false;
  sock.async_read_some(asio::buffer(buf), [&](const boost::system::error_code& ec, std::size_t got) {
    done = true;
    if (ec) return;
    static_cast<void>(dec.feed(std::span<const std::uint8_t>(buf.data(), got)));
  });
  const auto deadline = std::chrono::steady_clock::now() + 20s;
  while (!done && std::chrono::steady_clock::now() < deadline) io.run_for(10ms);
  const p::DecodeResult r = dec.next();
  ASSERT_EQ(r.status, p::DecodeStatus::kFrame);
  EXPECT_EQ(r.frame.header.transaction_id, 77);
  EXPECT_EQ(r.frame.header.kind, p::MessageKind::kResponse);
  EXPECT_TRUE(p::StateReply::decode(r.frame.payload).has_value());
  EXPECT_EQ(s.server().decode_errors(), 1U);
}

TEST(StationServer, StopClosesTheSession) {
  auto io = std::make_unique<asio::io_context>();
  StationServer server(*io, fast_gripper(), StationServer::Options{});
  server.start();
  std::thread t([&] { io->run(); });
  BlockingStationClient c;
  ASSERT_FALSE(c.connect(server.local_endpoint(), kTimeout));
  p::HeartbeatReply hb;
  ASSERT_FALSE(c.call(p::HeartbeatRequest{}, hb, kTimeout));
  server.stop();  // from another thread: posted to the server's strand
  const auto deadline = std::chrono::steady_clock::now() + 20s;
  while (server.sessions_closed() < 1 && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(5ms);
  EXPECT_EQ(server.sessions_closed(), 1U);
  EXPECT_TRUE(c.call(p::HeartbeatRequest{}, hb, kTimeout));
  io->stop();
  t.join();
}

}  // namespace
}  // namespace hbeam::station

namespace hbeam::station {
namespace {

// The daemon's layout: five stations, G and W1..W4, served from one io_context thread.
TEST(StationServer, FiveStationsShareOneIoContext) {
  asio::io_context io;
  std::vector<std::unique_ptr<StationServer>> servers;
  servers.push_back(std::make_unique<StationServer>(io, fast_gripper(), StationServer::Options{}));
  for (std::uint8_t id = 1; id <= 4; ++id) {
    StationConfig c = StationConfig::defaults(p::StationRole::kWelder, id);
    c.time_scale = 10.0;
    servers.push_back(std::make_unique<StationServer>(io, c, StationServer::Options{}));
  }
  for (auto& s : servers) s->start();
  std::thread t([&] { io.run(); });

  const std::array<double, 5> homes{0.0, 0.0, 8.0, 0.0, 8.0};
  for (std::size_t i = 0; i < servers.size(); ++i) {
    BlockingStationClient c;
    ASSERT_FALSE(c.connect(servers[i]->local_endpoint(), kTimeout));
    p::IdentifyReply id;
    ASSERT_FALSE(c.call(p::IdentifyRequest{}, id, kTimeout));
    EXPECT_EQ(id.station_id, i);
    EXPECT_EQ(id.role, i == 0 ? p::StationRole::kGripper : p::StationRole::kWelder);
    EXPECT_EQ(id.home_y, homes[i]);
    // Back-to-back calls issued from inside completion handlers are never refused as "in progress".
    int completed = 0;
    std::function<void(std::error_code, p::HeartbeatReply)> again = [&](std::error_code ec,
                                                                        p::HeartbeatReply) {
      EXPECT_FALSE(ec) << ec.message();
      if (++completed < 20) c.client().async_call(p::HeartbeatRequest{}, kTimeout, again);
    };
    c.client().async_call(p::HeartbeatRequest{}, kTimeout, again);
    const auto deadline = std::chrono::steady_clock::now() + 20s;
    while (completed < 20 && std::chrono::steady_clock::now() < deadline) c.run_for(5ms);
    EXPECT_EQ(completed, 20);
  }
  for (auto& s : servers) s->stop();
  io.stop();
  t.join();
}

}  // namespace
}  // namespace hbeam::station
