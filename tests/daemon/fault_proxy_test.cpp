// The fault proxy's own modes, on a plain TCP sink: what a scenario relies on it doing.

#include "fault_proxy.hpp"  // first: Asio headers

#include <gtest/gtest.h>

#include <chrono>
#include <string>
#include <thread>

namespace hbeam::daemon::test {
namespace {

namespace asio = boost::asio;
using asio::ip::tcp;
using namespace std::chrono_literals;

/// A client through the proxy to a sink that collects every byte; every wait is bounded.
class Link {
 public:
  Link() : acceptor_(io_, {asio::ip::make_address_v4("127.0.0.1"), 0}), proxy_(acceptor_.local_endpoint()) {
    client_.connect({asio::ip::make_address_v4("127.0.0.1"), proxy_.port()});
    client_.set_option(tcp::no_delay(true));
    acceptor_.async_accept(sink_, [this](const boost::system::error_code& ec) {
      if (!ec) read();
    });
  }
  FaultProxy& proxy() { return proxy_; }
  /// Writes bytes and waits (bounded) until the proxy has read them, so that each send is one chunk.
  void send(const std::string& bytes) {
    const std::uint64_t before = proxy_.counters(Direction::kToTarget).chunks_in;
    asio::write(client_, asio::buffer(bytes));
    const auto end = std::chrono::steady_clock::now() + 2s;
    while (proxy_.counters(Direction::kToTarget).chunks_in == before && std::chrono::steady_clock::now() < end)
      std::this_thread::sleep_for(1ms);
  }
  /// Runs the sink until it holds n bytes or the timeout passes; returns what it holds.
  std::string receive(std::size_t n, std::chrono::milliseconds timeout = 2s) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    while (got_.size() < n && std::chrono::steady_clock::now() < end) {
      io_.restart();
      io_.run_for(10ms);
    }
    return got_;
  }

 private:
  void read() {
    sink_.async_read_some(asio::buffer(buf_), [this](const boost::system::error_code& ec, std::size_t n) {
      if (ec) return;
      got_.append(buf_.data(), n);
      read();
    });
  }
  asio::io_context io_;
  tcp::acceptor acceptor_;
  FaultProxy proxy_;
  tcp::socket client_{io_};
  tcp::socket sink_{io_};
  std::array<char, 256> buf_{};
  std::string got_;
};

TEST(FaultProxy, PassesBytesInOrder) {
  Link link;
  link.send("A");
  link.send("B");
  EXPECT_EQ(link.receive(2), "AB");
}

TEST(FaultProxy, ReorderSwapsChunksInPairs) {
  Link link;
  (void)link.receive(0, 50ms);  // the sink accepts
  link.proxy().reorder(Direction::kToTarget, 2, 2s);  // a long window: a slow machine still swaps
  for (const char* chunk : {"A", "B", "C", "D", "E"}) link.send(chunk);
  EXPECT_EQ(link.receive(5), "BADCE");  // two pairs swapped, then order again
  EXPECT_EQ(link.proxy().counters(Direction::kToTarget).chunks_reordered, 2U);
}

TEST(FaultProxy, AReorderedChunkWithNoPartnerGoesAloneAfterTheWindow) {
  Link link;
  (void)link.receive(0, 50ms);
  link.proxy().reorder(Direction::kToTarget, 1);
  link.send("A");
  EXPECT_EQ(link.receive(1), "A");  // late, not lost
  EXPECT_EQ(link.proxy().counters(Direction::kToTarget).chunks_reordered, 0U);
  EXPECT_EQ(link.proxy().counters(Direction::kToTarget).chunks_held, 1U);
}

}  // namespace
}  // namespace hbeam::daemon::test
