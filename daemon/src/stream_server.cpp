#include "hbeam/daemon/stream_server.hpp"

namespace hbeam::daemon {

namespace asio = boost::asio;

bool is_normal_close(const boost::system::error_code& ec) noexcept {
  return ec == asio::error::eof || ec == asio::error::operation_aborted ||
         ec == asio::error::connection_reset || ec == asio::error::broken_pipe;
}

void close_socket(asio::ip::tcp::socket& socket) noexcept {
  boost::system::error_code ignored;
  socket.shutdown(asio::ip::tcp::socket::shutdown_both, ignored);
  socket.close(ignored);
}

std::string line_timeout_refusal(std::chrono::milliseconds timeout) {
  return "line not finished within " + std::to_string(timeout.count()) + " ms of its first byte";
}

std::string line_refusal(LineFramer::Result result, const LineFramer& framer) {
  if (result == LineFramer::Result::kTooLong)
    return "line too long (max " + std::to_string(framer.max_line()) + " bytes)";
  if (result == LineFramer::Result::kNulByte)
    return "line holds a NUL byte (at byte " + std::to_string(framer.line().find('\0')) + "): refused";
  return {};
}

}  // namespace hbeam::daemon
