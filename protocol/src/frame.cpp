#include "hbeam/protocol/frame.hpp"

#include <cstring>

#include "hbeam/protocol/byte_io.hpp"
#include "hbeam/protocol/crc32c.hpp"

namespace hbeam::protocol {

std::size_t seal_frame(const FrameHeader& header, std::size_t payload_length,
                       std::span<std::uint8_t> out) noexcept {
  if (payload_length > kMaxPayloadSize || out.size() < kHeaderSize + payload_length + kCrcSize) {
    return 0;
  }
  ByteWriter w(out.first(kHeaderSize));
  w.put_u8(kMagic0);
  w.put_u8(kMagic1);
  w.put_u8(kProtocolVersion);
  w.put_u8(static_cast<std::uint8_t>(header.kind));
  w.put_u16(header.transaction_id);
  w.put_u8(header.station_id);
  w.put_u8(static_cast<std::uint8_t>(header.function));
  w.put_u16(static_cast<std::uint16_t>(payload_length));
  const std::size_t body = kHeaderSize + payload_length;
  ByteWriter crc(out.subspan(body, kCrcSize));
  crc.put_u32(crc32c(out.first(body)));
  return body + kCrcSize;
}

std::size_t encode_frame(const FrameHeader& header, std::span<const std::uint8_t> payload,
                         std::span<std::uint8_t> out) noexcept {
  if (payload.size() > kMaxPayloadSize || out.size() < kHeaderSize + payload.size() + kCrcSize) {
    return 0;
  }
  if (!payload.empty()) {
    // memmove: the caller may pass a payload that already lives inside out.
    std::memmove(out.data() + kHeaderSize, payload.data(), payload.size());
  }
  return seal_frame(header, payload.size(), out);
}

std::size_t resync_offset(std::span<const std::uint8_t> in) noexcept {
  for (std::size_t i = 1; i < in.size(); ++i) {
    if (in[i] == kMagic0 && (i + 1 == in.size() || in[i + 1] == kMagic1)) {
      return i;
    }
  }
  return in.size();
}

namespace {

DecodeResult error(DecodeError e, std::span<const std::uint8_t> in) noexcept {
  DecodeResult r;
  r.status = DecodeStatus::kError;
  r.error = e;
  r.consumed = resync_offset(in);
  return r;
}

DecodeResult need_more() noexcept {
  return DecodeResult{};
}

}  // namespace

DecodeResult decode_frame(std::span<const std::uint8_t> in) noexcept {
  // Check each header byte as soon as it is there, so garbage is rejected without waiting.
  if (in.empty()) return need_more();
  if (in[0] != kMagic0) return error(DecodeError::kBadMagic, in);
  if (in.size() < 2) return need_more();
  if (in[1] != kMagic1) return error(DecodeError::kBadMagic, in);
  if (in.size() < 3) return need_more();
  if (in[2] != kProtocolVersion) return error(DecodeError::kBadVersion, in);
  if (in.size() < 4) return need_more();
  if (!is_valid_message_kind(in[3])) return error(DecodeError::kBadKind, in);
  if (in.size() < kHeaderSize) return need_more();

  ByteReader r(in.first(kHeaderSize));
  r.skip(3);  // magic and version, checked above
  FrameHeader h;
  h.kind = static_cast<MessageKind>(r.get_u8());
  h.transaction_id = r.get_u16();
  h.station_id = r.get_u8();
  h.function = static_cast<FunctionCode>(r.get_u8());
  h.payload_length = r.get_u16();
  if (h.payload_length > kMaxPayloadSize) return error(DecodeError::kOversized, in);

  const std::size_t body = kHeaderSize + h.payload_length;
  const std::size_t total = body + kCrcSize;
  if (in.size() < total) return need_more();
  ByteReader crc_reader(in.subspan(body, kCrcSize));
  if (crc_reader.get_u32() != crc32c(in.first(body))) return error(DecodeError::kBadCrc, in);

  DecodeResult out;
  out.status = DecodeStatus::kFrame;
  out.consumed = total;
  out.frame.header = h;
  out.frame.payload = in.subspan(kHeaderSize, h.payload_length);
  out.frame.bytes = in.first(total);
  return out;
}

}  // namespace hbeam::protocol
