// The fine print of protocol/README.md ("Precedence of exceptions", "Every state x every request",
// "Fine print", "Golden exchanges"), pinned against the station's real request handling. Most tests
// feed wire bytes to a RequestDispatcher over a StationModel and step station time by hand, so they
// are exact; golden exchanges and table rows must also appear verbatim in the README (read at run
// time) so that the spec and the code cannot drift apart. Only the two rules that live in the
// server (framing errors, telemetry timing) run over loopback TCP, with every wait bounded.

#include <gtest/gtest.h>

#include <array>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "hbeam/protocol/frame_decoder.hpp"
#include "hbeam/protocol/messages.hpp"
#include "hbeam/protocol/transaction_tracker.hpp"
#include "hbeam/station/request_dispatcher.hpp"
#include "hbeam/station/station_client.hpp"
#include "hbeam/station/station_server.hpp"
#include "../protocol/hex_bytes.hpp"

namespace hbeam::station {
namespace {

namespace asio = boost::asio;
namespace p = hbeam::protocol;
using tcp = asio::ip::tcp;
using namespace std::chrono_literals;

constexpr auto kTimeout = 5s;

using protocol::golden::hex;

// Spaced lower-case hex, as the README writes frames, so that a mismatch reads like the spec.
std::string to_hex(std::span<const std::uint8_t> b) { return protocol::golden::to_hex(b, " "); }

std::string readme_text() { return protocol::golden::read_text(HBEAM_PROTOCOL_README); }

// True if the README holds these bytes as one `inline span` or fenced block of hex pairs.
bool in_readme(const std::string& spaced_hex) {
  std::string want;
  for (const char c : spaced_hex) {
    if (!std::isspace(static_cast<unsigned char>(c))) want += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  }
  for (const std::string& run : protocol::golden::hex_runs(readme_text()))
    if (run == want) return true;
  return false;
}

// The trimmed cells of the README table row whose first cell is label (empty if there is none).
std::vector<std::string> readme_row(const std::string& label) {
  std::istringstream lines(readme_text());
  std::string line;
  while (std::getline(lines, line)) {
    if (line.empty() || line.front() != '|') continue;
    std::vector<std::string> cells;
    std::istringstream parts(line.substr(1));
    std::string cell;
    while (std::getline(parts, cell, '|')) {
      const auto b = cell.find_first_not_of(' ');
      const auto e = cell.find_last_not_of(' ');
      cells.push_back(b == std::string::npos ? std::string() : cell.substr(b, e - b + 1));
    }
    if (!cells.empty() && cells.front() == label) return cells;
  }
  return {};
}

std::string number(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

// One station's request handling without sockets: bytes in, bytes out, time stepped by hand.
class Bench {
 public:
  explicit Bench(StationConfig config = StationConfig::defaults(p::StationRole::kGripper, 0))
      : model_(std::move(config)), dispatcher_(model_) {}

  // Hands one whole frame to the station; returns its reply frame (empty: no reply).
  std::vector<std::uint8_t> exchange(std::span<const std::uint8_t> frame) {
    const p::DecodeResult in = p::decode_frame(frame);
    EXPECT_EQ(in.status, p::DecodeStatus::kFrame) << to_hex(frame);
    EXPECT_EQ(in.consumed, frame.size());
    std::array<std::uint8_t, p::kMaxFrameSize> out{};
    const std::size_t n = dispatcher_.handle(in.frame, out);
    return {out.begin(), out.begin() + static_cast<std::ptrdiff_t>(n)};
  }
  std::string exchange_hex(const std::string& request) { return to_hex(exchange(hex(request))); }

  // Sends a typed request (txn 1, to this station) and returns the reply frame.
  template <class Request>
  std::vector<std::uint8_t> send(const Request& req) {
    std::array<std::uint8_t, p::kMaxFrameSize> buf{};
    const std::size_t n = p::encode_request(1, model_.config().id, req, buf);
    return exchange(std::span<const std::uint8_t>(buf.data(), n));
  }
  // Sends a request with any function and payload bytes.
  std::vector<std::uint8_t> send_raw(p::FunctionCode fn, std::vector<std::uint8_t> payload,
                                     std::uint8_t station, p::MessageKind kind = p::MessageKind::kRequest) {
    std::array<std::uint8_t, p::kMaxFrameSize> buf{};
    const std::size_t n = p::encode_frame(p::FrameHeader{kind, 1, station, fn, 0}, payload, buf);
    return exchange(std::span<const std::uint8_t>(buf.data(), n));
  }
  std::vector<std::uint8_t> send_raw(p::FunctionCode fn, std::vector<std::uint8_t> payload) {
    return send_raw(fn, std::move(payload), model_.config().id);
  }

  // Brings the station from power-on into state s by requests, as a master would.
  void enter(p::StationState s) {
    using S = p::StationState;
    if (s == S::kSafe || s == S::kOperational) {
      ASSERT_FALSE(refusal(send(p::SetStateRequest{S::kSafe})));
    }
    if (s == S::kOperational) {
      ASSERT_FALSE(refusal(send(p::SetStateRequest{S::kOperational})));
    }
    if (s == S::kFault) {
      ASSERT_FALSE(refusal(send(p::InjectFaultRequest{p::FaultCode::kServo})));
    }
    ASSERT_EQ(model_.state(), s);
  }

  p::StateReply read() {
    const auto reply = send(p::ReadStateRequest{});
    const p::DecodeResult r = p::decode_frame(reply);
    EXPECT_EQ(r.status, p::DecodeStatus::kFrame);
    return p::StateReply::decode(r.frame.payload).value_or(p::StateReply{});
  }

  // The exception code of a reply frame, nullopt if it is not an exception.
  static std::optional<p::ExceptionCode> refusal(const std::vector<std::uint8_t>& reply) {
    const p::DecodeResult r = p::decode_frame(reply);
    if (r.status != p::DecodeStatus::kFrame || r.frame.header.kind != p::MessageKind::kException)
      return std::nullopt;
    const auto e = p::ExceptionPayload::decode(r.frame.payload);
    return e ? std::optional(e->code) : std::nullopt;
  }

  StationModel& model() { return model_; }
  RequestDispatcher& dispatcher() { return dispatcher_; }

 private:
  StationModel model_;
  RequestDispatcher dispatcher_;
};

std::optional<p::ExceptionCode> refusal(const std::vector<std::uint8_t>& reply) {
  return Bench::refusal(reply);
}

std::vector<std::uint8_t> f64_pair(double a, double b) {
  std::vector<std::uint8_t> out(16);
  p::ByteWriter w(out);
  w.put_f64(a);
  w.put_f64(b);
  return out;
}

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// --- Precedence of exceptions -----------------------------------------------------------------

TEST(ProtocolSpec, WrongStationWinsOverUnknownFunction) {
  Bench b;
  const std::string request = "48 42 01 01 00 10 03 55 00 00 e4 3c 3f 29";
  const std::string reply = "48 42 01 03 00 10 00 55 00 01 07 17 b5 8c 5a";
  EXPECT_EQ(b.exchange_hex(request), reply);
  EXPECT_TRUE(in_readme(request));
  EXPECT_TRUE(in_readme(reply));
}

TEST(ProtocolSpec, WrongStationWinsOverBadPayload) {
  Bench b;
  const std::vector<std::uint8_t> junk{1, 2, 3};
  EXPECT_EQ(refusal(b.send_raw(p::FunctionCode::kMoveBase, junk, 3)), p::ExceptionCode::kWrongStation);
  EXPECT_EQ(refusal(b.send_raw(p::FunctionCode::kSetState, {9}, 3)), p::ExceptionCode::kWrongStation);
  // ... and over every state and range rule: it is checked first.
  b.enter(p::StationState::kFault);
  EXPECT_EQ(refusal(b.send_raw(p::FunctionCode::kMoveBase, f64_pair(99.0, 1.0), 3)),
            p::ExceptionCode::kWrongStation);
}

TEST(ProtocolSpec, UnknownFunctionWinsOverBadPayload) {
  Bench b;
  // The payload of an unknown function is never looked at, whatever its length.
  EXPECT_EQ(refusal(b.send_raw(p::FunctionCode{0x55}, {1, 2, 3})), p::ExceptionCode::kUnknownFunction);
  EXPECT_EQ(refusal(b.send_raw(p::FunctionCode::kTelemetry, std::vector<std::uint8_t>(69, 0xFF))),
            p::ExceptionCode::kUnknownFunction);
}

TEST(ProtocolSpec, NonRequestsGetNoReplyWhateverTheirAddressOrFunction) {
  Bench b;
  b.enter(p::StationState::kOperational);
  for (const auto kind : {p::MessageKind::kResponse, p::MessageKind::kException, p::MessageKind::kEvent}) {
    EXPECT_TRUE(b.send_raw(p::FunctionCode{0x55}, {1}, 3, kind).empty());
    EXPECT_TRUE(b.send_raw(p::FunctionCode::kMoveBase, f64_pair(9.0, 1.0), 0, kind).empty());
  }
  EXPECT_EQ(b.dispatcher().ignored_frames(), 6U);
}

TEST(ProtocolSpec, DecodingErrorsWinOverStateErrors) {
  Bench b;
  // INIT: an undefined state is bad payload, not wrong state; so are program 0 and fault 0.
  EXPECT_EQ(refusal(b.send_raw(p::FunctionCode::kSetState, {4})), p::ExceptionCode::kBadPayload);
  EXPECT_EQ(refusal(b.send_raw(p::FunctionCode::kRunProgram, {0, 0, 0, 0, 1})), p::ExceptionCode::kBadPayload);
  EXPECT_EQ(refusal(b.send_raw(p::FunctionCode::kInjectFault, {0})), p::ExceptionCode::kBadPayload);
  EXPECT_EQ(refusal(b.send_raw(p::FunctionCode::kResetFault, {0})), p::ExceptionCode::kBadPayload);
  // FAULT: a NaN target is bad payload, not fault active (golden).
  b.enter(p::StationState::kFault);
  const std::string request =
      "48 42 01 01 00 11 00 03 00 10 7f f8 00 00 00 00 00 00 3f f0 00 00 00 00 00 00 31 6e 9e 9c";
  const std::string reply = "48 42 01 03 00 11 00 03 00 01 02 4b f3 0f f7";
  EXPECT_EQ(b.exchange_hex(request), reply);
  EXPECT_TRUE(in_readme(request));
  EXPECT_TRUE(in_readme(reply));
  EXPECT_EQ(refusal(b.send_raw(p::FunctionCode::kSetState, {})), p::ExceptionCode::kBadPayload);
}

TEST(ProtocolSpec, FaultActiveWinsOverWrongState) {
  Bench b;
  b.enter(p::StationState::kFault);
  // set state FAULT would be an illegal transition anywhere else.
  EXPECT_EQ(refusal(b.send(p::SetStateRequest{p::StationState::kFault})), p::ExceptionCode::kFaultActive);
  EXPECT_EQ(refusal(b.send(p::MoveBaseRequest{1.0, 1.0})), p::ExceptionCode::kFaultActive);
}

TEST(ProtocolSpec, StateErrorsWinOverRoleAndRangeErrors) {
  Bench b;
  // INIT: a target outside the track is wrong state, not out of range (golden).
  const std::string request =
      "48 42 01 01 00 12 00 03 00 10 40 22 00 00 00 00 00 00 3f f0 00 00 00 00 00 00 64 2f a9 f0";
  const std::string reply = "48 42 01 03 00 12 00 03 00 01 05 ab 85 a0 c6";
  EXPECT_EQ(b.exchange_hex(request), reply);
  EXPECT_TRUE(in_readme(request));
  EXPECT_TRUE(in_readme(reply));
  EXPECT_EQ(refusal(b.send(p::MoveBaseRequest{1.0, -1.0})), p::ExceptionCode::kWrongState);
  // A weld on the gripper is a role error (bad payload) only where motion is allowed.
  EXPECT_EQ(refusal(b.send(p::RunProgramRequest{p::ProgramKind::kWeld, 1})), p::ExceptionCode::kWrongState);
  b.enter(p::StationState::kSafe);
  EXPECT_EQ(refusal(b.send(p::RunProgramRequest{p::ProgramKind::kWeld, 1})), p::ExceptionCode::kWrongState);
  EXPECT_FALSE(refusal(b.send(p::InjectFaultRequest{p::FaultCode::kArm})));
  EXPECT_EQ(refusal(b.send(p::RunProgramRequest{p::ProgramKind::kWeld, 1})), p::ExceptionCode::kFaultActive);
  EXPECT_EQ(refusal(b.send(p::MoveBaseRequest{9.0, 1.0})), p::ExceptionCode::kFaultActive);
}

TEST(ProtocolSpec, RoleAndRangeErrorsWinOverBusy) {
  Bench b;
  b.enter(p::StationState::kOperational);
  // A program waits for the base: a move would be busy, an out-of-range one is out of range.
  ASSERT_FALSE(refusal(b.send(p::MoveBaseRequest{4.0, 2.0})));
  ASSERT_FALSE(refusal(b.send(p::RunProgramRequest{p::ProgramKind::kGrip, 1})));
  ASSERT_TRUE(b.model().program_waiting());
  EXPECT_EQ(refusal(b.send(p::MoveBaseRequest{2.0, 2.0})), p::ExceptionCode::kBusy);
  EXPECT_EQ(refusal(b.send(p::MoveBaseRequest{8.5, 2.0})), p::ExceptionCode::kOutOfRange);
  EXPECT_EQ(refusal(b.send(p::MoveBaseRequest{2.0, 0.0})), p::ExceptionCode::kOutOfRange);
  // A program runs: another would be busy, one of the wrong role is bad payload.
  Bench c;
  c.enter(p::StationState::kOperational);
  ASSERT_FALSE(refusal(c.send(p::RunProgramRequest{p::ProgramKind::kGrip, 1})));
  EXPECT_EQ(refusal(c.send(p::RunProgramRequest{p::ProgramKind::kRivet, 2})), p::ExceptionCode::kBusy);
  EXPECT_EQ(refusal(c.send(p::RunProgramRequest{p::ProgramKind::kWeld, 2})), p::ExceptionCode::kBadPayload);
}

TEST(ProtocolSpec, SubscribeRateIsCheckedInEveryState) {
  for (const auto s : {p::StationState::kInit, p::StationState::kSafe, p::StationState::kOperational,
                       p::StationState::kFault}) {
    Bench b;
    b.enter(s);
    EXPECT_EQ(refusal(b.send(p::SubscribeTelemetryRequest{101})), p::ExceptionCode::kOutOfRange);
    EXPECT_FALSE(refusal(b.send(p::SubscribeTelemetryRequest{100})));
  }
}

// A bad-CRC frame is dropped without a reply; the next valid request is answered.
TEST(ProtocolSpec, FramingErrorsGetNoReply) {
  asio::io_context server_io;
  StationConfig config = StationConfig::defaults(p::StationRole::kGripper, 0);
  config.time_scale = 10.0;
  StationServer server(server_io, config, StationServer::Options{});
  server.start();
  std::thread server_thread([&] { server_io.run(); });

  asio::io_context io;
  tcp::socket sock(io);
  sock.connect(server.local_endpoint());
  std::vector<std::uint8_t> out = hex("48 42 01 01 00 01 00 09 00 00 00 00 00 00");  // heartbeat, CRC 0
  const auto good = hex("48 42 01 01 00 00 00 09 00 00 18 74 b0 4f");                // heartbeat, txn 0
  out.insert(out.end(), good.begin(), good.end());
  asio::write(sock, asio::buffer(out));

  p::FrameDecoder dec;
  std::array<std::uint8_t, 512> buf{};
  std::optional<p::Frame> first;
  std::vector<std::uint8_t> first_bytes;
  std::function<void()> read = [&] {
    sock.async_read_some(asio::buffer(buf), [&](const boost::system::error_code& ec, std::size_t got) {
      if (ec) return;
      static_cast<void>(dec.feed(std::span<const std::uint8_t>(buf.data(), got)));
      const p::DecodeResult r = dec.next();
      if (r.status == p::DecodeStatus::kFrame) {
        first = r.frame;
        return;
      }
      read();
    });
  };
  read();
  const auto deadline = std::chrono::steady_clock::now() + 20s;
  while (!first && std::chrono::steady_clock::now() < deadline) io.run_for(10ms);
  ASSERT_TRUE(first.has_value());
  EXPECT_EQ(first->header.transaction_id, 0);  // the good request's: nothing came for the bad one
  EXPECT_EQ(first->header.kind, p::MessageKind::kResponse);
  EXPECT_EQ(server.decode_errors(), 1U);
  server.stop();
  server_io.stop();
  server_thread.join();
}

// --- Every state x every request ----------------------------------------------------------------

struct TableRow {
  std::string label;  // the README row's first cell
  p::MessageKind kind;
  p::FunctionCode function;
  std::vector<std::uint8_t> payload;
  std::array<std::string, 4> cells;  // INIT, SAFE, OPERATIONAL, FAULT
};

// "ok": answered, state unchanged; a state name: answered, now in that state; a number: that
// exception, state unchanged; "none": no reply.
std::string outcome(Bench& b, const TableRow& row) {
  const p::StationState before = b.model().state();
  const auto reply = b.send_raw(row.function, row.payload, 0, row.kind);
  if (reply.empty()) return b.model().state() == before ? "none" : "state changed without a reply";
  const p::DecodeResult r = p::decode_frame(reply);
  EXPECT_EQ(r.status, p::DecodeStatus::kFrame);
  if (const auto code = refusal(reply)) {
    if (b.model().state() != before) return "state changed by a refusal";
    return std::to_string(static_cast<int>(*code));
  }
  EXPECT_EQ(r.frame.header.kind, p::MessageKind::kResponse);
  if (row.function == p::FunctionCode::kSetState || row.function == p::FunctionCode::kResetFault ||
      row.function == p::FunctionCode::kInjectFault) {
    // A transition reply carries the state after the request.
    EXPECT_EQ(p::TransitionReply::decode(r.frame.payload).value_or(p::TransitionReply{}).state,
              b.model().state())
        << row.label;
  }
  if (b.model().state() == before) return "ok";
  return std::string(p::to_string(b.model().state()));
}

TEST(ProtocolSpec, StateByRequestTable) {
  using F = p::FunctionCode;
  const auto req = p::MessageKind::kRequest;
  const std::vector<TableRow> rows{
      {"0x01 identify", req, F::kIdentify, {}, {"ok", "ok", "ok", "ok"}},
      {"0x02 read state", req, F::kReadState, {}, {"ok", "ok", "ok", "ok"}},
      {"0x03 move base (target in the track, speed > 0)", req, F::kMoveBase, f64_pair(1.0, 1.0),
       {"5", "5", "ok", "6"}},
      {"0x04 stop", req, F::kStop, {}, {"ok", "ok", "ok", "ok"}},
      {"0x05 run program (of the station's role)", req, F::kRunProgram, {1, 0, 0, 0, 7}, {"5", "5", "ok", "6"}},
      {"0x06 set state INIT", req, F::kSetState, {0}, {"ok", "5", "5", "6"}},
      {"0x06 set state SAFE", req, F::kSetState, {1}, {"SAFE", "ok", "SAFE", "6"}},
      {"0x06 set state OPERATIONAL", req, F::kSetState, {2}, {"5", "OPERATIONAL", "ok", "6"}},
      {"0x06 set state FAULT", req, F::kSetState, {3}, {"5", "5", "5", "6"}},
      {"0x07 subscribe (rate 0..100)", req, F::kSubscribeTelemetry, {0, 10}, {"ok", "ok", "ok", "ok"}},
      {"0x08 reset fault", req, F::kResetFault, {}, {"5", "5", "5", "SAFE"}},
      {"0x09 heartbeat", req, F::kHeartbeat, {}, {"ok", "ok", "ok", "ok"}},
      {"0x41 inject fault (1..3)", req, F::kInjectFault, {2}, {"FAULT", "FAULT", "FAULT", "ok"}},
      {"0x0A or any other code", req, F::kTelemetry, {}, {"1", "1", "1", "1"}},
      {"a frame of kind 2, 3 or 4", p::MessageKind::kResponse, F::kHeartbeat, {}, {"none", "none", "none", "none"}},
  };
  const std::array<p::StationState, 4> states{p::StationState::kInit, p::StationState::kSafe,
                                              p::StationState::kOperational, p::StationState::kFault};
  EXPECT_EQ(readme_row("request"),
            (std::vector<std::string>{"request", "INIT", "SAFE", "OPERATIONAL", "FAULT"}));
  for (const TableRow& row : rows) {
    std::vector<std::string> got{row.label};
    for (std::size_t i = 0; i < states.size(); ++i) {
      Bench b;
      b.enter(states[i]);
      const std::string cell = outcome(b, row);
      EXPECT_EQ(cell, row.cells[i]) << row.label << " in " << p::to_string(states[i]);
      got.push_back(cell);
    }
    EXPECT_EQ(readme_row(row.label), got) << "README row for " << row.label;
  }
  // Other unknown codes behave as 0x0A.
  Bench b;
  EXPECT_EQ(refusal(b.send_raw(p::FunctionCode{0x00}, {})), p::ExceptionCode::kUnknownFunction);
  EXPECT_EQ(refusal(b.send_raw(p::FunctionCode{0xFF}, {})), p::ExceptionCode::kUnknownFunction);
}

// --- Fine print -------------------------------------------------------------------------------

TEST(ProtocolSpec, InjectFaultTakesInitToFault) {
  Bench b;
  const std::string request = "48 42 01 01 00 13 00 41 00 01 01 05 96 da e8";
  const std::string reply = "48 42 01 02 00 13 00 41 00 01 03 3f e9 2d 76";
  EXPECT_EQ(b.exchange_hex(request), reply);
  EXPECT_TRUE(in_readme(request));
  EXPECT_TRUE(in_readme(reply));
  EXPECT_EQ(b.model().fault(), p::FaultCode::kServo);
  // Reset fault leaves it in SAFE, not INIT.
  EXPECT_FALSE(refusal(b.send(p::ResetFaultRequest{})));
  EXPECT_EQ(b.model().state(), p::StationState::kSafe);
}

TEST(ProtocolSpec, SetStateInitInFaultIsFaultActive) {
  Bench b;
  b.enter(p::StationState::kFault);
  const std::string request = "48 42 01 01 00 14 00 06 00 01 00 c3 12 42 6b";
  const std::string reply = "48 42 01 03 00 14 00 06 00 01 06 77 cb 5f cd";
  EXPECT_EQ(b.exchange_hex(request), reply);
  EXPECT_TRUE(in_readme(request));
  EXPECT_TRUE(in_readme(reply));
}

TEST(ProtocolSpec, SecondFaultKeepsTheFirstCode) {
  Bench b;
  b.enter(p::StationState::kFault);  // servo (1)
  const std::string inject = "48 42 01 01 00 15 00 41 00 01 03 8d d4 3d ab";
  const std::string inject_reply = "48 42 01 02 00 15 00 41 00 01 03 56 90 ba c2";
  const std::string heartbeat = "48 42 01 01 00 16 00 09 00 00 07 31 b0 74";
  const std::string heartbeat_reply = "48 42 01 02 00 16 00 09 00 02 03 01 22 eb c2 cf";
  EXPECT_EQ(b.exchange_hex(inject), inject_reply);  // accepted, not refused
  EXPECT_EQ(b.exchange_hex(heartbeat), heartbeat_reply);
  for (const auto& h : {inject, inject_reply, heartbeat, heartbeat_reply}) EXPECT_TRUE(in_readme(h)) << h;
  EXPECT_EQ(b.read().fault, p::FaultCode::kServo);
}

TEST(ProtocolSpec, TrackEndsAreInsideTheTrack) {
  // W2 (station 2, track [1, 8]) moves to its low end (golden).
  Bench w2(StationConfig::defaults(p::StationRole::kWelder, 2));
  w2.enter(p::StationState::kOperational);
  const std::string request =
      "48 42 01 01 00 17 02 03 00 10 3f f0 00 00 00 00 00 00 40 08 00 00 00 00 00 00 50 ef 87 68";
  const std::string reply =
      "48 42 01 02 00 17 02 03 00 10 3f f0 00 00 00 00 00 00 40 08 00 00 00 00 00 00 ce 9b 97 20";
  EXPECT_EQ(w2.exchange_hex(request), reply);
  EXPECT_TRUE(in_readme(request));
  EXPECT_TRUE(in_readme(reply));
  // Every station: both ends are accepted, the next double outside either is out of range.
  for (const auto& config : {StationConfig::defaults(p::StationRole::kGripper, 0),
                             StationConfig::defaults(p::StationRole::kWelder, 1),
                             StationConfig::defaults(p::StationRole::kWelder, 2),
                             StationConfig::defaults(p::StationRole::kWelder, 3),
                             StationConfig::defaults(p::StationRole::kWelder, 4)}) {
    Bench b(config);
    b.enter(p::StationState::kOperational);
    const double lo = config.track_min;
    const double hi = config.track_max;
    EXPECT_FALSE(refusal(b.send(p::MoveBaseRequest{lo, 1.0}))) << station_name(config);
    EXPECT_FALSE(refusal(b.send(p::MoveBaseRequest{hi, 1.0}))) << station_name(config);
    EXPECT_EQ(refusal(b.send(p::MoveBaseRequest{std::nextafter(lo, -1e9), 1.0})), p::ExceptionCode::kOutOfRange);
    EXPECT_EQ(refusal(b.send(p::MoveBaseRequest{std::nextafter(hi, 1e9), 1.0})), p::ExceptionCode::kOutOfRange);
  }
}

TEST(ProtocolSpec, StationTimeHasStepResolution) {
  Bench b;
  EXPECT_EQ(b.read().station_time_us, 0U);
  EXPECT_EQ(b.model().advance(0.05), 0U);  // half a step: the clock does not move
  EXPECT_EQ(b.read().station_time_us, 0U);
  EXPECT_EQ(b.model().advance(0.05), 1U);
  EXPECT_EQ(b.read().station_time_us, 100'000U);
  EXPECT_EQ(b.model().advance(0.27), 2U);
  EXPECT_EQ(b.read().station_time_us, 300'000U);
  EXPECT_EQ(b.model().telemetry().station_time_us, 300'000U);  // events carry the same clock
}

// Events run on their own timer, 1/rate of station time apart, not on the step clock: at 3 Hz
// their stamps step by 0.3 or 0.4 s and keep the mean rate. Wall-clock timing: only the span of
// 30 intervals is asserted, with a margin for a loaded machine.
TEST(ProtocolSpec, TelemetryAtRatesNotDividingTenHzKeepsItsMeanRate) {
  asio::io_context server_io;
  StationConfig config = StationConfig::defaults(p::StationRole::kGripper, 0);
  // Real time: a step every 100 ms, an event every 333 ms. Faster scales leave a sanitizer build too
  // little slack (a stall of 4 periods re-bases a timer, and the two timers differ in period).
  config.time_scale = 1.0;
  StationServer::Options options;
  options.read_timeout = 30s;  // the client only listens for the 10 s of events
  StationServer server(server_io, config, options);
  server.start();
  std::thread server_thread([&] { server_io.run(); });
  struct Joiner {  // an ASSERT's early return still stops and joins the server's thread
    StationServer& server;
    asio::io_context& io;
    std::thread& thread;
    ~Joiner() {
      server.stop();
      io.stop();
      if (thread.joinable()) thread.join();
    }
  } joiner{server, server_io, server_thread};
  {
    BlockingStationClient c;
    ASSERT_FALSE(c.connect(server.local_endpoint(), kTimeout));
    std::vector<p::TelemetryEvent> events;
    c.client().set_telemetry_handler([&](const p::TelemetryEvent& e) { events.push_back(e); });
    p::SubscribeTelemetryReply sub;
    ASSERT_FALSE(c.call(p::SubscribeTelemetryRequest{3}, sub, kTimeout));
    const auto deadline = std::chrono::steady_clock::now() + 30s;
    while (events.size() < 31 && std::chrono::steady_clock::now() < deadline) c.run_for(10ms);
    ASSERT_GE(events.size(), 31U);
    for (std::size_t i = 0; i < 31; ++i) {
      EXPECT_EQ(events[i].sequence, i);
      EXPECT_EQ(events[i].station_time_us % 100'000U, 0U);  // a step's time, never between steps
    }
    const double span_s = static_cast<double>(events[30].station_time_us - events[0].station_time_us) / 1e6;
    // 30 / 3 Hz = 10 s; a step-rounded period would give 9 s (0.3) or 12 s (0.4).
    EXPECT_NEAR(span_s, 10.0, 0.45);
    ASSERT_FALSE(c.call(p::SubscribeTelemetryRequest{0}, sub, kTimeout));
  }
}

TEST(ProtocolSpec, TelemetrySequenceRestartsOnlyWhenTheRateChanges) {
  Bench b;
  std::array<std::uint8_t, p::kMaxFrameSize> buf{};
  auto next_sequence = [&] {
    const std::size_t n = b.dispatcher().encode_telemetry(buf);
    const p::DecodeResult r = p::decode_frame(std::span<const std::uint8_t>(buf.data(), n));
    return p::TelemetryEvent::decode(r.frame.payload).value_or(p::TelemetryEvent{}).sequence;
  };
  ASSERT_FALSE(refusal(b.send(p::SubscribeTelemetryRequest{5})));
  EXPECT_EQ(next_sequence(), 0U);
  EXPECT_EQ(next_sequence(), 1U);
  ASSERT_FALSE(refusal(b.send(p::SubscribeTelemetryRequest{5})));  // same rate: numbering goes on
  EXPECT_EQ(next_sequence(), 2U);
  ASSERT_FALSE(refusal(b.send(p::SubscribeTelemetryRequest{7})));
  EXPECT_EQ(next_sequence(), 0U);
}

TEST(ProtocolSpec, ProgramStepNeverReachesTotalInARead) {
  Bench b;
  b.enter(p::StationState::kOperational);
  ASSERT_FALSE(refusal(b.send(p::RunProgramRequest{p::ProgramKind::kGrip, 9})));
  for (std::uint16_t i = 0; i < 10; ++i) {
    const p::StateReply s = b.read();
    EXPECT_EQ(s.program, p::ProgramKind::kGrip);
    EXPECT_EQ(s.program_step, i);
    EXPECT_EQ(s.program_total, 10);
    b.model().step();
  }
  // The step that completes the program also ends it.
  const p::StateReply done = b.read();
  EXPECT_EQ(done.program, p::ProgramKind::kNone);
  EXPECT_EQ(done.program_step, 0);
  EXPECT_EQ(done.program_total, 0);
  EXPECT_EQ(done.plate_id, 0U);
  // A program paused in SAFE shows its step, still below total.
  ASSERT_FALSE(refusal(b.send(p::RunProgramRequest{p::ProgramKind::kRivet, 9})));
  for (int i = 0; i < 19; ++i) {
    ASSERT_FALSE(refusal(b.send(p::HeartbeatRequest{})));  // keeps the watchdog fed
    b.model().step();
  }
  ASSERT_FALSE(refusal(b.send(p::SetStateRequest{p::StationState::kSafe})));
  b.model().step();
  const p::StateReply paused = b.read();
  EXPECT_EQ(paused.program, p::ProgramKind::kRivet);
  EXPECT_EQ(paused.program_step, 19);
  EXPECT_EQ(paused.program_total, 20);
}

TEST(ProtocolSpec, TransactionIdZeroIsAnsweredAndEchoed) {
  Bench b;
  const std::string request = "48 42 01 01 00 00 00 09 00 00 18 74 b0 4f";
  const std::string reply = "48 42 01 02 00 00 00 09 00 02 00 00 0d da 8f b2";
  EXPECT_EQ(b.exchange_hex(request), reply);
  EXPECT_TRUE(in_readme(request));
  EXPECT_TRUE(in_readme(reply));
  // hbeam's master never issues 0, so such a reply is never its current one.
  p::TransactionTracker t;
  for (int i = 0; i < 65536; ++i) ASSERT_NE(t.begin(p::FunctionCode::kHeartbeat), 0);
  EXPECT_EQ(t.match(p::FrameHeader{p::MessageKind::kResponse, 0, 0, p::FunctionCode::kHeartbeat, 2}),
            p::ReplyMatch::kUnknown);
}

TEST(ProtocolSpec, BaseMovesTwoStepsAfterTheLastFrame) {
  for (const auto& config :
       {StationConfig::defaults(p::StationRole::kGripper, 0), StationConfig::defaults(p::StationRole::kWelder, 1)}) {
    Bench b(config);
    ASSERT_EQ(b.model().watchdog_steps(), 3U);  // 300 ms / 0.1 s
    b.enter(p::StationState::kOperational);
    ASSERT_FALSE(refusal(b.send(p::MoveBaseRequest{7.0, config.vmax})));  // the last frame
    // Watched through the model, not by requests: a read would feed the watchdog.
    b.model().step();
    b.model().step();
    EXPECT_EQ(b.model().state(), p::StationState::kOperational);
    EXPECT_NEAR(b.model().base_y(), 2 * config.vmax * 0.1, 1e-9) << station_name(config);
    b.model().step();  // the third step trips before it moves
    EXPECT_EQ(b.model().state(), p::StationState::kSafe);
    EXPECT_NEAR(b.model().base_y(), 2 * config.vmax * 0.1, 1e-9);
    const p::StateReply s = b.read();
    EXPECT_EQ(s.base_velocity, 0.0);
    EXPECT_EQ(s.target_y, s.base_y);
    EXPECT_EQ(b.model().watchdog_trips(), 1U);
  }
}

TEST(ProtocolSpec, StationIdentities) {
  struct Expected {
    p::StationRole role;
    std::uint8_t id;
    const char* name;
    double track_min, track_max, home_y, vmax;
  };
  const std::array<Expected, 5> stations{{
      {p::StationRole::kGripper, 0, "G", 0.0, 8.0, 0.0, 2.0},
      {p::StationRole::kWelder, 1, "W1", 0.0, 7.0, 0.0, 3.0},
      {p::StationRole::kWelder, 2, "W2", 1.0, 8.0, 8.0, 3.0},
      {p::StationRole::kWelder, 3, "W3", 0.0, 7.0, 0.0, 3.0},
      {p::StationRole::kWelder, 4, "W4", 1.0, 8.0, 8.0, 3.0},
  }};
  for (const Expected& e : stations) {
    Bench b(StationConfig::defaults(e.role, e.id));
    const auto reply = b.send(p::IdentifyRequest{});
    const p::DecodeResult r = p::decode_frame(reply);
    ASSERT_EQ(r.status, p::DecodeStatus::kFrame);
    const auto id = p::IdentifyReply::decode(r.frame.payload);
    ASSERT_TRUE(id.has_value());
    EXPECT_EQ(id->role, e.role);
    EXPECT_EQ(id->station_id, e.id);
    EXPECT_EQ(id->track_min, e.track_min) << e.name;
    EXPECT_EQ(id->track_max, e.track_max) << e.name;
    EXPECT_EQ(id->home_y, e.home_y) << e.name;
    EXPECT_EQ(id->vmax, e.vmax) << e.name;
    EXPECT_EQ(readme_row(e.name), (std::vector<std::string>{e.name, std::to_string(e.id),
                                                            std::string(p::to_string(e.role)),
                                                            number(e.track_min), number(e.track_max),
                                                            number(e.home_y), number(e.vmax)}))
        << "README row for " << e.name;
  }
  // Golden: identify to any station (FF), txn 1, answered by G and by W2.
  const std::string request = "48 42 01 01 00 01 ff 01 00 00 30 37 09 64";
  const std::string g_reply =
      "48 42 01 02 00 01 00 01 00 23 01 00 01 00 00 00 00 00 00 00 00 40 20 00 00 00 00 00 00 40 00 00 "
      "00 00 00 00 00 00 00 00 00 00 00 00 00 22 8b 2e 60";
  const std::string w2_reply =
      "48 42 01 02 00 01 02 01 00 23 02 02 01 3f f0 00 00 00 00 00 00 40 20 00 00 00 00 00 00 40 08 00 "
      "00 00 00 00 00 40 20 00 00 00 00 00 00 b5 a6 4e f9";
  Bench g;
  Bench w2(StationConfig::defaults(p::StationRole::kWelder, 2));
  EXPECT_EQ(g.exchange_hex(request), g_reply);
  EXPECT_EQ(w2.exchange_hex(request), w2_reply);
  for (const auto& h : {request, g_reply, w2_reply}) EXPECT_TRUE(in_readme(h)) << h;
}

}  // namespace
}  // namespace hbeam::station
