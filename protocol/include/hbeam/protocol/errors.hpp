#pragma once
// std::error_code support for the protocol's codes, so that callers on the network path can return
// a station's refusal (ExceptionCode) or a framing error (DecodeError) as one std::error_code.

#include <system_error>

#include "hbeam/protocol/codes.hpp"

namespace hbeam::protocol {

/// Why the decoder rejected the bytes at the head of its input (see README "Decoding").
enum class DecodeError : std::uint8_t {
  kBadMagic = 1,    ///< the first two bytes are not 0x48 0x42 ("HB")
  kBadVersion = 2,  ///< the version byte is not kProtocolVersion
  kBadKind = 3,     ///< the message kind byte is not 1..4
  kOversized = 4,   ///< the payload length field exceeds kMaxPayloadSize
  kBadCrc = 5,      ///< the CRC-32C trailer does not match the frame
};

/// Category of ExceptionCode error codes ("hbeam.station_exception").
[[nodiscard]] const std::error_category& exception_category() noexcept;
/// Category of DecodeError error codes ("hbeam.decode").
[[nodiscard]] const std::error_category& decode_category() noexcept;

/// Makes an error_code of exception_category().
[[nodiscard]] std::error_code make_error_code(ExceptionCode e) noexcept;
/// Makes an error_code of decode_category().
[[nodiscard]] std::error_code make_error_code(DecodeError e) noexcept;

/// Short name of a decode error, e.g. "bad_crc".
[[nodiscard]] std::string_view to_string(DecodeError e) noexcept;
/// Short name of an exception code, e.g. "wrong_state".
[[nodiscard]] std::string_view to_string(ExceptionCode e) noexcept;

}  // namespace hbeam::protocol

/// ExceptionCode converts implicitly to std::error_code.
template <>
struct std::is_error_code_enum<hbeam::protocol::ExceptionCode> : std::true_type {};
/// DecodeError converts implicitly to std::error_code.
template <>
struct std::is_error_code_enum<hbeam::protocol::DecodeError> : std::true_type {};
