#include "hbeam/daemon/station_link.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>

#include "hbeam/protocol/errors.hpp"

namespace hbeam::daemon {

namespace p = hbeam::protocol;

bool is_link_failure(std::error_code ec) noexcept {
  if (!ec) return false;
  if (ec.category() == p::exception_category()) return false;
  if (ec == station::ClientError::kBadReply) return false;
  return true;
}

StationLink::StationLink(boost::asio::any_io_executor ex, std::string name, p::StationRole role, std::uint8_t id,
                         boost::asio::ip::tcp::endpoint endpoint, LinkTiming timing)
    : client_(ex),
      retry_timer_(ex),
      name_(std::move(name)),
      role_(role),
      id_(id),
      endpoint_(std::move(endpoint)),
      timing_(timing),
      backoff_(timing.backoff_min) {}

StationLink::~StationLink() {
  stopped_ = true;
  retry_timer_.cancel();
}

void StationLink::set_handlers(UpHandler up, DownHandler down) {
  on_up_ = std::move(up);
  on_down_ = std::move(down);
}

void StationLink::set_telemetry_handler(station::StationClient::TelemetryHandler handler) {
  client_.set_telemetry_handler(std::move(handler));
}

void StationLink::start() {
  stopped_ = false;
  connect();
}

void StationLink::stop() {
  stopped_ = true;
  retry_timer_.cancel();
  ++generation_;
  status_ = Status::kDown;
  client_.close();
}

void StationLink::connect() {
  if (stopped_) return;
  status_ = Status::kConnecting;
  const std::uint64_t gen = ++generation_;
  client_.set_station_id(p::kAnyStation);
  client_.async_connect(endpoint_, timing_.connect_timeout, [this, gen](std::error_code ec) {
    if (gen != generation_ || stopped_) return;
    if (ec) {
      spdlog::debug("link {}: connect to {}:{} failed: {}", name_, endpoint_.address().to_string(),
                    endpoint_.port(), ec.message());
      return retry_later();
    }
    on_connected();
  });
}

void StationLink::on_connected() {
  const std::uint64_t gen = generation_;
  // The bring-up runs outside the request queue: nothing else may talk to the station before it.
  const auto sent = std::chrono::steady_clock::now();
  client_.async_call(p::IdentifyRequest{}, timing_.request_timeout, [this, gen, sent](std::error_code ec,
                                                                                       p::IdentifyReply who) {
    count_reply(ec, std::chrono::steady_clock::now() - sent);
    if (gen != generation_ || stopped_) return;
    if (ec) {
      spdlog::warn("link {}: identify failed: {}", name_, ec.message());
      client_.close();
      return retry_later();
    }
    if (who.role != role_ || who.station_id != id_ || who.protocol_version != p::kProtocolVersion) {
      spdlog::error("link {}: station at {}:{} is {} id {} (protocol {}), expected {} id {}", name_,
                    endpoint_.address().to_string(), endpoint_.port(), p::to_string(who.role), who.station_id,
                    who.protocol_version, p::to_string(role_), id_);
      client_.close();
      return retry_later();
    }
    client_.set_station_id(id_);
    const auto sent2 = std::chrono::steady_clock::now();
    client_.async_call(p::ReadStateRequest{}, timing_.request_timeout, [this, gen, sent2](std::error_code ec2,
                                                                                           p::StateReply st) {
      count_reply(ec2, std::chrono::steady_clock::now() - sent2);
      if (gen != generation_ || stopped_) return;
      if (ec2) {
        client_.close();
        return retry_later();
      }
      auto finish = [this, gen](const p::StateReply& s) {
        if (gen != generation_ || stopped_) return;
        status_ = Status::kUp;
        backoff_ = timing_.backoff_min;
        ++connects_;
        spdlog::info("link {}: up ({}:{}), station {}", name_, endpoint_.address().to_string(),
                     endpoint_.port(), p::to_string(s.state));
        if (on_up_) on_up_(s);
        pump();
      };
      if (st.state != p::StationState::kInit) return finish(st);
      const auto sent3 = std::chrono::steady_clock::now();
      client_.async_call(p::SetStateRequest{p::StationState::kSafe}, timing_.request_timeout,
                         [this, gen, st, finish, sent3](std::error_code ec3, p::TransitionReply tr) mutable {
                           count_reply(ec3, std::chrono::steady_clock::now() - sent3);
                           if (gen != generation_ || stopped_) return;
                           if (is_link_failure(ec3)) {
                             client_.close();
                             return retry_later();
                           }
                           if (!ec3) st.state = tr.state;
                           finish(st);
                         });
    });
  });
}

void StationLink::retry_later() {
  if (stopped_) return;
  status_ = Status::kDown;
  retry_timer_.expires_after(backoff_);
  backoff_ = std::min(backoff_ * 2, timing_.backoff_max);
  retry_timer_.async_wait([this](const boost::system::error_code& ec) {
    if (ec || stopped_) return;
    connect();
  });
}

void StationLink::fail(std::error_code ec) {
  if (status_ != Status::kUp) return;
  ++failures_;
  ++generation_;
  spdlog::warn("link {}: lost: {}", name_, ec.message());
  client_.close();
  status_ = Status::kDown;
  if (on_down_) on_down_(ec);
  retry_later();
}

std::uint64_t StationLink::frames_received() const noexcept {
  return replies_ + client_.telemetry_received() + client_.stale_replies() + client_.unknown_replies();
}

void StationLink::count_reply(std::error_code ec, std::chrono::steady_clock::duration elapsed) {
  if (ec == station::ClientError::kNotConnected || ec == station::ClientError::kRequestInProgress) return;
  ++frames_sent_;
  // A reply frame arrived: a response, a station refusal, or a payload that did not decode.
  const bool replied = !ec || ec.category() == p::exception_category() || ec == station::ClientError::kBadReply;
  if (!replied) return;
  ++replies_;
  if (ec == station::ClientError::kBadReply) ++bad_replies_;
  if (on_round_trip_) on_round_trip_(elapsed);
}

void StationLink::pump() {
  if (busy_ || queue_.empty()) return;
  // While the link is down the client completes the request at once with kNotConnected.
  auto op = std::move(queue_.front());
  queue_.pop_front();
  busy_ = true;
  op();
}

}  // namespace hbeam::daemon
