// A station driver's first steps on the installed hbeam libraries: encode a request frame and parse
// it back with hbeam::protocol, then ask an emulated station (hbeam::station, on 127.0.0.1 only)
// who it is, as a master would ask the driver's own station.

#include "hbeam/station/station_client.hpp"  // first: Asio headers (see station/detail/asio.hpp)
#include "hbeam/station/station_server.hpp"

#include <array>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <exception>
#include <string>
#include <thread>

#include "hbeam/protocol/frame.hpp"
#include "hbeam/protocol/frame_decoder.hpp"
#include "hbeam/protocol/messages.hpp"
#include "hbeam/station/station_config.hpp"

namespace {

namespace p = hbeam::protocol;
namespace s = hbeam::station;

// Reports what went wrong; the exit status of a failed step.
int fail(const std::string& what) {
  std::fprintf(stderr, "station_driver: %s\n", what.c_str());
  return 1;
}

// Encodes a move-base request, decodes it with the stream decoder as a station would; 0 when both agree.
int frame_round_trip() {
  const p::MoveBaseRequest request{.target_y = 3.5, .speed = 1.5};
  std::array<std::uint8_t, p::MoveBaseRequest::kWireSize> payload{};
  p::ByteWriter writer(payload);
  request.encode(writer);
  const p::FrameHeader header{.kind = p::MessageKind::kRequest,
                              .transaction_id = 7,
                              .station_id = 2,
                              .function = p::MoveBaseRequest::kFunction};
  std::array<std::uint8_t, p::kMaxFrameSize> frame{};
  const std::size_t size = p::encode_frame(header, payload, frame);
  if (size == 0) return fail("encode_frame: the frame does not fit");
  std::printf("encoded %zu bytes:", size);
  for (std::size_t i = 0; i < size; ++i) std::printf(" %02x", frame[i]);
  std::printf("\n");

  p::FrameDecoder decoder;
  if (decoder.feed(std::span<const std::uint8_t>(frame.data(), size)) != size) return fail("feed: buffer full");
  const p::DecodeResult result = decoder.next();
  if (result.status != p::DecodeStatus::kFrame) return fail("decode: no frame");
  const auto decoded = p::MoveBaseRequest::decode(result.frame.payload);
  if (!decoded || *decoded != request) return fail("decode: the payload does not round-trip");
  const p::FrameHeader& h = result.frame.header;
  std::printf("decoded: %s %s station %u transaction %u target_y %.2f speed %.2f\n",
              std::string(p::to_string(h.kind)).c_str(), std::string(p::to_string(h.function)).c_str(),
              unsigned{h.station_id}, unsigned{h.transaction_id}, decoded->target_y, decoded->speed);
  return 0;
}

// Serves an emulated W2 on an ephemeral loopback port and identifies it through the blocking client.
int identify_emulated_station() {
  boost::asio::io_context io;
  s::StationServer server(io, s::StationConfig::defaults(p::StationRole::kWelder, 2),
                          boost::asio::ip::tcp::endpoint(boost::asio::ip::make_address_v4("127.0.0.1"), 0));
  server.start();
  std::thread runner([&io] { io.run(); });

  s::BlockingStationClient client;
  p::IdentifyReply reply;
  std::error_code ec = client.connect(server.local_endpoint(), std::chrono::seconds(5));
  if (!ec) ec = client.call(p::IdentifyRequest{}, reply, std::chrono::seconds(5));
  client.close();
  server.stop();
  runner.join();
  if (ec) return fail("identify: " + ec.message());
  std::printf("identify: %s id %u track [%.1f, %.1f] vmax %.1f home %.1f\n",
              std::string(p::to_string(reply.role)).c_str(), unsigned{reply.station_id}, reply.track_min,
              reply.track_max, reply.vmax, reply.home_y);
  return 0;
}

}  // namespace

int main() {
  try {
    if (frame_round_trip() != 0) return 1;
    if (identify_emulated_station() != 0) return 1;
  } catch (const std::exception& e) {
    return fail(e.what());
  }
  std::printf("station_driver: ok\n");
  return 0;
}
