#pragma once
// Frame layout (big-endian; README "Frame"):
//   0 magic 0x48 0x42 | 2 version | 3 kind | 4 transaction id u16 | 6 station id | 7 function |
//   8 payload length u16 | 10 payload | 10+N CRC-32C u32 over bytes [0, 10+N)

#include <cstddef>
#include <cstdint>
#include <span>

#include "hbeam/protocol/codes.hpp"
#include "hbeam/protocol/errors.hpp"

namespace hbeam::protocol {

/// First magic byte ('H').
inline constexpr std::uint8_t kMagic0 = 0x48;
/// Second magic byte ('B').
inline constexpr std::uint8_t kMagic1 = 0x42;
/// Bytes before the payload.
inline constexpr std::size_t kHeaderSize = 10;
/// Bytes of the CRC-32C trailer.
inline constexpr std::size_t kCrcSize = 4;
/// Largest payload a frame may carry; a larger length field is kOversized before anything is read.
inline constexpr std::size_t kMaxPayloadSize = 1024;
/// Largest frame: header, largest payload, CRC.
inline constexpr std::size_t kMaxFrameSize = kHeaderSize + kMaxPayloadSize + kCrcSize;

/// The header fields a caller chooses (magic, version and length are the codec's business).
struct FrameHeader {
  MessageKind kind = MessageKind::kRequest;         ///< request, response, exception or event
  std::uint16_t transaction_id = 0;                 ///< chosen by the master, echoed by the station
  std::uint8_t station_id = 0;                      ///< addressee (requests) or sender (replies, events)
  FunctionCode function = FunctionCode::kIdentify;  ///< may hold an undefined value (decoded as is)
  std::uint16_t payload_length = 0;                 ///< filled in by the encoder and decoder

  /// Field-wise equality.
  friend bool operator==(const FrameHeader&, const FrameHeader&) = default;
};

/// A decoded frame; payload and bytes point into the decoder's input.
struct Frame {
  FrameHeader header;                     ///< decoded header
  std::span<const std::uint8_t> payload;  ///< the payload bytes
  std::span<const std::uint8_t> bytes;    ///< the whole frame, header to CRC
};

/// Writes a complete frame (header, a copy of payload, CRC) into out; returns its size, or 0 if the
/// payload exceeds kMaxPayloadSize or out is too small. header.payload_length is ignored.
[[nodiscard]] std::size_t encode_frame(const FrameHeader& header, std::span<const std::uint8_t> payload,
                                       std::span<std::uint8_t> out) noexcept;

/// Completes a frame whose payload_length bytes of payload already sit at out[kHeaderSize...]:
/// writes the header in front and the CRC behind; returns the frame size, or 0 if it cannot fit.
[[nodiscard]] std::size_t seal_frame(const FrameHeader& header, std::size_t payload_length,
                                     std::span<std::uint8_t> out) noexcept;

/// Outcome of one decode attempt.
enum class DecodeStatus : std::uint8_t {
  kFrame,     ///< a complete, valid frame at the head of the input
  kNeedMore,  ///< the head of the input is a valid prefix; more bytes are needed
  kError,     ///< the head of the input is not a frame; skip `consumed` bytes to resynchronise
};

/// Result of decode_frame: the status, why (kError only), how many input bytes to drop, the frame.
struct DecodeResult {
  DecodeStatus status = DecodeStatus::kNeedMore;  ///< frame, need more or error
  DecodeError error = DecodeError::kBadMagic;     ///< meaningful only when status == kError
  std::size_t consumed = 0;                       ///< bytes the caller should drop from the head
  Frame frame{};                                  ///< meaningful only when status == kFrame
};

/// Decodes the frame at the head of in, allocating nothing and never throwing. On kError, consumed
/// is at least 1 and skips to the next possible magic (README "Resynchronisation").
[[nodiscard]] DecodeResult decode_frame(std::span<const std::uint8_t> in) noexcept;

/// Index of the first possible frame start after in[0]: a 0x48 followed by 0x42 or by the end of
/// input; in.size() if there is none.
[[nodiscard]] std::size_t resync_offset(std::span<const std::uint8_t> in) noexcept;

}  // namespace hbeam::protocol
