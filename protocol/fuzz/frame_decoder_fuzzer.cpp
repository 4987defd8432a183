// libFuzzer harness for the frame decoder and the typed payload decoders.
//
// Checks, on arbitrary bytes: decode_frame never reads out of bounds (ASan), always makes progress
// on errors, and reports sizes that add up; the stream decoder (FrameDecoder, fed in chunks whose
// sizes come from the input) finds exactly the same frames as decode_frame walking the whole input;
// every frame re-encodes to its own bytes; and every payload that a typed decoder accepts (from a
// frame, or the raw input itself) re-encodes to the same payload bytes. A violated property traps.

#include <algorithm>
#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "hbeam/protocol/frame.hpp"
#include "hbeam/protocol/frame_decoder.hpp"
#include "hbeam/protocol/messages.hpp"
#include "hbeam/protocol/transaction_tracker.hpp"

namespace {

namespace p = hbeam::protocol;

void check(bool ok) {
  if (!ok) __builtin_trap();
}

// If M decodes the payload, its encoding must be the payload again.
template <class M>
void round_trip(std::span<const std::uint8_t> payload) {
  const auto m = M::decode(payload);
  if (!m) return;
  std::array<std::uint8_t, M::kWireSize + 1> buf{};
  p::ByteWriter w(buf);
  m->encode(w);
  check(!w.overflow() && w.size() == payload.size());
  for (std::size_t i = 0; i < payload.size(); ++i) check(buf[i] == payload[i]);
}

void check_payloads(std::span<const std::uint8_t> payload) {
  round_trip<p::Ack>(payload);
  round_trip<p::IdentifyRequest>(payload);
  round_trip<p::IdentifyReply>(payload);
  round_trip<p::ReadStateRequest>(payload);
  round_trip<p::StateReply>(payload);
  round_trip<p::MoveBaseRequest>(payload);
  round_trip<p::MoveBaseReply>(payload);
  round_trip<p::StopRequest>(payload);
  round_trip<p::RunProgramRequest>(payload);
  round_trip<p::RunProgramReply>(payload);
  round_trip<p::SetStateRequest>(payload);
  round_trip<p::TransitionReply>(payload);
  round_trip<p::SubscribeTelemetryRequest>(payload);
  round_trip<p::SubscribeTelemetryReply>(payload);
  round_trip<p::ResetFaultRequest>(payload);
  round_trip<p::HeartbeatRequest>(payload);
  round_trip<p::HeartbeatReply>(payload);
  round_trip<p::InjectFaultRequest>(payload);
  round_trip<p::TelemetryEvent>(payload);
  round_trip<p::ExceptionPayload>(payload);
}

void check_frame(const p::Frame& f) {
  check(f.bytes.size() == p::kHeaderSize + f.payload.size() + p::kCrcSize);
  check(f.header.payload_length == f.payload.size());
  std::array<std::uint8_t, p::kMaxFrameSize> buf{};
  const std::size_t n = p::encode_frame(f.header, f.payload, buf);
  check(n == f.bytes.size());
  for (std::size_t i = 0; i < n; ++i) check(buf[i] == f.bytes[i]);
  check_payloads(f.payload);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::span<const std::uint8_t> input(data, size);

  // 0. The raw input as a payload: mutated frames rarely pass the CRC, so the typed decoders also
  //    get the bytes directly.
  check_payloads(input.first(std::min(size, p::kMaxPayloadSize)));

  // 1. Walk the whole input with the stateless decoder.
  std::vector<std::vector<std::uint8_t>> frames;
  p::TransactionTracker tracker;
  static_cast<void>(tracker.begin(p::FunctionCode::kReadState));
  std::span<const std::uint8_t> rest = input;
  while (!rest.empty()) {
    const p::DecodeResult r = p::decode_frame(rest);
    check(r.consumed <= rest.size());
    if (r.status == p::DecodeStatus::kNeedMore) {
      check(r.consumed == 0);
      break;
    }
    if (r.status == p::DecodeStatus::kError) {
      check(r.consumed >= 1);
    } else {
      check(r.consumed == r.frame.bytes.size());
      check_frame(r.frame);
      static_cast<void>(tracker.match(r.frame.header));
      frames.emplace_back(r.frame.bytes.begin(), r.frame.bytes.end());
    }
    rest = rest.subspan(r.consumed);
  }

  // 2. The stream decoder, fed in chunks of 1..64 bytes chosen by a generator seeded from the input,
  //    must find the same frames.
  p::FrameDecoder decoder;
  std::uint32_t lcg = static_cast<std::uint32_t>(size) * 2654435761U + (size > 0 ? data[0] : 0U);
  std::size_t found = 0;
  rest = input;
  std::size_t guard = 0;
  while (!rest.empty()) {
    check(++guard <= 4 * size + 16);
    lcg = lcg * 1664525U + 1013904223U;
    const std::size_t chunk = std::min<std::size_t>(rest.size(), 1 + (lcg >> 26));
    rest = rest.subspan(decoder.feed(rest.first(chunk)));
    for (;;) {
      const p::DecodeResult r = decoder.next();
      if (r.status == p::DecodeStatus::kNeedMore) break;
      if (r.status == p::DecodeStatus::kFrame) {
        check(found < frames.size());
        const auto& want = frames[found++];
        check(want.size() == r.frame.bytes.size());
        for (std::size_t i = 0; i < want.size(); ++i) check(want[i] == r.frame.bytes[i]);
      }
    }
  }
  check(found == frames.size());
  return 0;
}
