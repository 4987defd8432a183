#include "hbeam/protocol/errors.hpp"

#include <string>

namespace hbeam::protocol {
namespace {

class ExceptionCategory final : public std::error_category {
 public:
  const char* name() const noexcept override { return "hbeam.station_exception"; }
  std::string message(int v) const override { return std::string(to_string(static_cast<ExceptionCode>(v))); }
};

class DecodeCategory final : public std::error_category {
 public:
  const char* name() const noexcept override { return "hbeam.decode"; }
  std::string message(int v) const override { return std::string(to_string(static_cast<DecodeError>(v))); }
};

}  // namespace

const std::error_category& exception_category() noexcept {
  static const ExceptionCategory category;
  return category;
}

const std::error_category& decode_category() noexcept {
  static const DecodeCategory category;
  return category;
}

std::error_code make_error_code(ExceptionCode e) noexcept {
  return {static_cast<int>(e), exception_category()};
}

std::error_code make_error_code(DecodeError e) noexcept {
  return {static_cast<int>(e), decode_category()};
}

std::string_view to_string(DecodeError e) noexcept {
  switch (e) {
    case DecodeError::kBadMagic:
      return "bad_magic";
    case DecodeError::kBadVersion:
      return "bad_version";
    case DecodeError::kBadKind:
      return "bad_kind";
    case DecodeError::kOversized:
      return "oversized";
    case DecodeError::kBadCrc:
      return "bad_crc";
  }
  return "unknown decode error";
}

std::string_view to_string(ExceptionCode e) noexcept {
  switch (e) {
    case ExceptionCode::kUnknownFunction:
      return "unknown_function";
    case ExceptionCode::kBadPayload:
      return "bad_payload";
    case ExceptionCode::kOutOfRange:
      return "out_of_range";
    case ExceptionCode::kBusy:
      return "busy";
    case ExceptionCode::kWrongState:
      return "wrong_state";
    case ExceptionCode::kFaultActive:
      return "fault_active";
    case ExceptionCode::kWrongStation:
      return "wrong_station";
  }
  return "unknown exception code";
}

}  // namespace hbeam::protocol
