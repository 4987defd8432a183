// StationClient against a scripted fake station (raw sockets), to show that stale and unknown
// transaction ids are dropped and that exceptions, bad replies and telemetry are handled.

#include "hbeam/station/station_client.hpp"

#include <gtest/gtest.h>

#include <array>
#include <chrono>
#include <thread>
#include <vector>

#include "hbeam/protocol/messages.hpp"

namespace hbeam::station {
namespace {

namespace asio = boost::asio;
namespace p = hbeam::protocol;
using tcp = asio::ip::tcp;
using namespace std::chrono_literals;

// Reads one whole frame from a blocking socket.
p::FrameHeader read_frame(tcp::socket& s) {
  std::array<std::uint8_t, p::kMaxFrameSize> buf{};
  asio::read(s, asio::buffer(buf.data(), p::kHeaderSize));
  const std::size_t len = (std::size_t{buf[8]} << 8) | buf[9];
  asio::read(s, asio::buffer(buf.data() + p::kHeaderSize, len + p::kCrcSize));
  const p::DecodeResult r =
      p::decode_frame(std::span<const std::uint8_t>(buf.data(), p::kHeaderSize + len + 4));
  EXPECT_EQ(r.status, p::DecodeStatus::kFrame);
  return r.frame.header;
}

template <class Reply>
void send_reply(tcp::socket& s, p::FrameHeader request, std::uint16_t txn, const Reply& reply) {
  std::array<std::uint8_t, p::kMaxFrameSize> buf{};
  request.transaction_id = txn;
  const std::size_t n = p::encode_response(request, 0, reply, buf);
  asio::write(s, asio::buffer(buf.data(), n));
}

// A one-connection fake station whose behaviour is a function run on its own thread.
class FakeStation {
 public:
  template <class Script>
  explicit FakeStation(Script script)
      : acceptor_(io_, tcp::endpoint(asio::ip::make_address_v4("127.0.0.1"), 0)), thread_([this, script] {
          tcp::socket s(io_);
          acceptor_.accept(s);
          try {
            script(s);
          } catch (const boost::system::system_error&) {
            // The client went away: the script ends.
          }
        }) {}
  ~FakeStation() { thread_.join(); }
  FakeStation(const FakeStation&) = delete;
  FakeStation& operator=(const FakeStation&) = delete;
  [[nodiscard]] tcp::endpoint endpoint() const { return acceptor_.local_endpoint(); }

 private:
  asio::io_context io_;
  tcp::acceptor acceptor_;
  std::thread thread_;
};

p::StateReply state_at(double y) {
  p::StateReply s;
  s.base_y = y;
  s.target_y = y;
  return s;
}

TEST(StationClient, DropsStaleAndUnknownReplies) {
  FakeStation fake([](tcp::socket& s) {
    const p::FrameHeader first = read_frame(s);  // not answered in time
    const p::FrameHeader second = read_frame(s);
    send_reply(s, first, first.transaction_id, state_at(1.0));    // late: stale
    send_reply(s, second, 999, state_at(9.0));                    // never issued: unknown
    send_reply(s, second, second.transaction_id, state_at(2.0));  // the real one
    read_frame(s);                                                // wait for the client to finish
  });
  BlockingStationClient c;
  ASSERT_FALSE(c.connect(fake.endpoint(), 5s));
  p::StateReply st;
  EXPECT_EQ(c.call(p::ReadStateRequest{}, st, 300ms), ClientError::kTimedOut);
  ASSERT_FALSE(c.call(p::ReadStateRequest{}, st, 5s));
  EXPECT_EQ(st.base_y, 2.0);
  EXPECT_EQ(c.client().stale_replies(), 1U);
  EXPECT_EQ(c.client().unknown_replies(), 1U);
  p::HeartbeatReply hb;
  static_cast<void>(c.call(p::HeartbeatRequest{}, hb, 50ms));  // lets the script end
}

TEST(StationClient, ExceptionsBadRepliesAndTelemetry) {
  FakeStation fake([](tcp::socket& s) {
    std::array<std::uint8_t, p::kMaxFrameSize> buf{};
    // 1: an exception.
    p::FrameHeader h = read_frame(s);
    std::size_t n = p::encode_exception(h, 0, p::ExceptionCode::kBusy, buf);
    asio::write(s, asio::buffer(buf.data(), n));
    // 2: a telemetry event, then a reply whose payload is too short for a state reply.
    h = read_frame(s);
    p::TelemetryEvent e;
    e.sequence = 3;
    e.base_y = 4.5;
    n = p::encode_message(p::FrameHeader{p::MessageKind::kEvent, 0, 0, p::FunctionCode::kTelemetry, 0}, e,
                          buf);
    asio::write(s, asio::buffer(buf.data(), n));
    n = p::encode_response(h, 0, p::Ack{}, buf);
    asio::write(s, asio::buffer(buf.data(), n));
    read_frame(s);
  });
  BlockingStationClient c;
  std::vector<p::TelemetryEvent> events;
  c.client().set_telemetry_handler([&](const p::TelemetryEvent& ev) { events.push_back(ev); });
  ASSERT_FALSE(c.connect(fake.endpoint(), 5s));
  p::MoveBaseReply mv;
  EXPECT_EQ(c.call(p::MoveBaseRequest{1.0, 1.0}, mv, 5s), p::ExceptionCode::kBusy);
  p::StateReply st;
  EXPECT_EQ(c.call(p::ReadStateRequest{}, st, 5s), ClientError::kBadReply);
  ASSERT_EQ(events.size(), 1U);
  EXPECT_EQ(events[0].sequence, 3U);
  EXPECT_EQ(events[0].base_y, 4.5);
  EXPECT_EQ(c.client().telemetry_received(), 1U);
  p::HeartbeatReply hb;
  static_cast<void>(c.call(p::HeartbeatRequest{}, hb, 50ms));
}

TEST(StationClient, NotConnectedAndRefused) {
  BlockingStationClient c;
  p::HeartbeatReply hb;
  EXPECT_EQ(c.call(p::HeartbeatRequest{}, hb, 1s), ClientError::kNotConnected);
  // A port with nobody listening: bind one, note it, close it.
  asio::io_context io;
  tcp::acceptor a(io, tcp::endpoint(asio::ip::make_address_v4("127.0.0.1"), 0));
  const tcp::endpoint ep = a.local_endpoint();
  a.close();
  const std::error_code ec = c.connect(ep, 5s);
  EXPECT_TRUE(ec);
  EXPECT_FALSE(c.client().is_open());
}

}  // namespace
}  // namespace hbeam::station
