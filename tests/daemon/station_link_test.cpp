// StationLink against a real emulated station over loopback: the motion fence of a latched fault.

#include "hbeam/daemon/station_link.hpp"  // first: Asio headers

#include <gtest/gtest.h>

#include <chrono>
#include <optional>

#include "hbeam/station/station_server.hpp"

namespace hbeam::daemon {
namespace {

namespace asio = boost::asio;
namespace p = hbeam::protocol;
using namespace std::chrono_literals;

// Runs io until done() or the deadline; false on the deadline.
template <class Pred>
bool run_until(asio::io_context& io, Pred done, std::chrono::milliseconds deadline = 5000ms) {
  const auto end = std::chrono::steady_clock::now() + deadline;
  while (!done()) {
    if (std::chrono::steady_clock::now() > end) return false;
    io.run_for(5ms);
  }
  return true;
}

TEST(StationLink, MotionQueuedBeforeAFaultIsNeverWritten) {
  asio::io_context io;
  station::StationServer server(io, station::StationConfig::defaults(p::StationRole::kWelder, 1),
                                asio::ip::tcp::endpoint(asio::ip::make_address_v4("127.0.0.1"), 0));
  server.start();
  StationLink link(io.get_executor(), "W1", p::StationRole::kWelder, 1, server.local_endpoint(), LinkTiming{});
  bool up = false;
  link.set_handlers([&](const p::StateReply&) { up = true; }, [](std::error_code) {});
  link.start();
  ASSERT_TRUE(run_until(io, [&] { return up; }));
  bool operational = false;
  link.call(p::SetStateRequest{p::StationState::kOperational},
            [&](std::error_code ec, p::TransitionReply) { operational = !ec; });
  ASSERT_TRUE(run_until(io, [&] { return operational; }));

  // A read goes out first; the move and the program wait behind it when the fault latches.
  std::optional<std::error_code> read_ec, move_ec, program_ec, stop_ec;
  link.call(p::ReadStateRequest{}, [&](std::error_code ec, p::StateReply) { read_ec = ec; });
  link.call(p::MoveBaseRequest{3.0, 1.0}, [&](std::error_code ec, p::MoveBaseReply) { move_ec = ec; });
  link.call(p::RunProgramRequest{p::ProgramKind::kWeld, 7}, [&](std::error_code ec, p::RunProgramReply) {
    program_ec = ec;
  });
  link.cancel_queued_motion();
  link.call(p::StopRequest{}, [&](std::error_code ec, p::Ack) { stop_ec = ec; });
  // Motion queued after the fence is sent as usual (after reset and resume).
  std::optional<std::error_code> later_ec;
  ASSERT_TRUE(run_until(io, [&] { return read_ec && move_ec && program_ec && stop_ec; }));
  EXPECT_FALSE(*read_ec);
  EXPECT_EQ(*move_ec, std::errc::operation_canceled);
  EXPECT_EQ(*program_ec, std::errc::operation_canceled);
  EXPECT_FALSE(*stop_ec);
  EXPECT_EQ(link.motion_cancelled(), 2U);

  std::optional<p::StateReply> state;
  link.call(p::ReadStateRequest{}, [&](std::error_code ec, p::StateReply st) {
    if (!ec) state = st;
  });
  ASSERT_TRUE(run_until(io, [&] { return state.has_value(); }));
  EXPECT_EQ(state->target_y, state->base_y) << "the cancelled move reached the station";
  EXPECT_EQ(state->program, p::ProgramKind::kNone);

  link.call(p::MoveBaseRequest{2.0, 1.0}, [&](std::error_code ec, p::MoveBaseReply) { later_ec = ec; });
  ASSERT_TRUE(run_until(io, [&] { return later_ec.has_value(); }));
  EXPECT_FALSE(*later_ec) << later_ec->message();
  link.stop();
  server.stop();
}

}  // namespace
}  // namespace hbeam::daemon
