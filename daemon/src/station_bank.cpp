#include "hbeam/daemon/station_bank.hpp"

#include <boost/asio/post.hpp>

namespace hbeam::daemon {

namespace p = hbeam::protocol;
using Clock = std::chrono::steady_clock;

StationBank::StationBank(boost::asio::any_io_executor ex, const DaemonConfig& config,
                         const std::array<boost::asio::ip::tcp::endpoint, sim::kAgentCount>& endpoints,
                         prometheus::CellHistograms& histograms)
    : ex_(ex) {
  const LinkTiming timing{config.connect_timeout, config.request_timeout, config.backoff_min, config.backoff_max};
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    const auto& s = config.stations[i];
    links_[i] = std::make_unique<StationLink>(ex, s.name, s.role, s.id, endpoints[i], timing);
    links_[i]->set_handlers(
        [this, i](const p::StateReply& st) {
          const bool restarted = seen_[i] && st.station_time_us < live_[i].station_time_us;
          live_[i] = st;
          seen_[i] = true;
          if (on_up_) on_up_(i, st, restarted);
        },
        [this, i](std::error_code ec) {
          if (on_down_) on_down_(i, ec);
        });
    links_[i]->set_round_trip_observer([&histograms, i](Clock::duration d) {
      histograms.round_trip[i].observe(std::chrono::duration_cast<std::chrono::nanoseconds>(d));
    });
  }
}

StationBank::~StationBank() { stop(); }

void StationBank::set_handlers(UpHandler up, DownHandler down, ReadsDoneHandler reads_done) {
  on_up_ = std::move(up);
  on_down_ = std::move(down);
  on_reads_done_ = std::move(reads_done);
}

void StationBank::start() {
  for (auto& l : links_) l->start();
}

void StationBank::stop() {
  for (auto& l : links_) l->stop();
}

StationBank::ReadStart StationBank::read_all() {
  if (reads_in_flight_) return ReadStart::kInFlight;
  // Every link that is up is read, also while another is down: status shows the truth.
  std::array<bool, sim::kAgentCount> to_read{};
  pending_reads_ = 0;
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    read_ok_[i] = false;
    to_read[i] = links_[i]->up();
    pending_reads_ += to_read[i] ? 1 : 0;
  }
  if (pending_reads_ == 0) return ReadStart::kNoLink;
  reads_in_flight_ = true;
  read_started_ = Clock::now();
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    if (!to_read[i]) continue;
    links_[i]->call(p::ReadStateRequest{}, [this, i](std::error_code ec, p::StateReply st) {
      if (!ec) {
        live_[i] = st;
        read_answered_[i] = Clock::now();
        seen_[i] = true;
        read_ok_[i] = true;
      }
      if (--pending_reads_ == 0) {
        reads_in_flight_ = false;
        if (on_reads_done_) on_reads_done_();
      }
    });
  }
  return ReadStart::kStarted;
}

bool StationBank::all_read() const noexcept {
  for (const bool ok : read_ok_)
    if (!ok) return false;
  return true;
}

std::array<StationView, sim::kAgentCount> StationBank::views() const noexcept {
  std::array<StationView, sim::kAgentCount> v{};
  for (std::size_t i = 0; i < sim::kAgentCount; ++i)
    v[i] = {live_[i].base_y, live_[i].target_y, live_[i].program, live_[i].program_step};
  return v;
}

bool StationBank::enable(std::size_t i) {
  if (op_requested_[i]) return false;
  op_requested_[i] = true;
  links_[i]->call(p::SetStateRequest{p::StationState::kOperational},
                  [this, i](std::error_code, p::TransitionReply) { op_requested_[i] = false; });
  return true;
}

void StationBank::enable_all() {
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    if (!links_[i]->up() || live_[i].state == p::StationState::kFault) continue;
    // Sent even when one is out: a resume follows a stop that may have crossed it.
    op_requested_[i] = true;
    links_[i]->call(p::SetStateRequest{p::StationState::kOperational},
                    [this, i](std::error_code, p::TransitionReply) { op_requested_[i] = false; });
  }
}

void StationBank::stop_all(bool to_safe) {
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    links_[i]->cancel_queued_motion();  // a move queued this step must not follow the stop
    if (!links_[i]->up()) continue;
    links_[i]->call(p::StopRequest{}, [](std::error_code, p::Ack) {});
    if (to_safe && live_[i].state != p::StationState::kFault)
      links_[i]->call(p::SetStateRequest{p::StationState::kSafe}, [](std::error_code, p::TransitionReply) {});
  }
}

void StationBank::reset_faults() {
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    if (live_[i].state == p::StationState::kFault)
      links_[i]->call(p::ResetFaultRequest{}, [](std::error_code, p::TransitionReply) {});
  }
}

void StationBank::stop_and_safe_all(std::function<void()> done) {
  auto remaining = std::make_shared<int>(0);
  auto finish = std::make_shared<std::function<void()>>(std::move(done));
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    if (!links_[i]->up()) continue;
    ++*remaining;
    links_[i]->call(p::StopRequest{}, [](std::error_code, p::Ack) {});
    links_[i]->call(p::SetStateRequest{p::StationState::kSafe},
                    [remaining, finish](std::error_code, p::TransitionReply) {
                      if (--*remaining == 0 && *finish) (*finish)();
                    });
  }
  if (*remaining == 0) boost::asio::post(ex_, [finish] { if (*finish) (*finish)(); });
}

std::optional<std::string> StationBank::not_ready_reason() const {
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    const std::string& n = name(i);
    if (!links_[i]->up()) return "the link to " + n + " is down";
    if (!seen_[i]) return n + " has not been read yet";
    if (live_[i].state == p::StationState::kFault)
      return n + " is in FAULT (" + std::string(p::to_string(live_[i].fault)) + ")";
  }
  return std::nullopt;
}

nlohmann::json StationBank::links_json() const {
  nlohmann::json links = nlohmann::json::array();
  for (const auto& l : links_)
    links.push_back({{"name", l->name()},
                     {"up", l->up()},
                     {"connects", l->connects()},
                     {"failures", l->failures()},
                     {"frames_sent", l->frames_sent()},
                     {"motion_cancelled", l->motion_cancelled()},
                     {"frames_received", l->frames_received()},
                     {"frames_rejected",
                      {{"stale", l->stale_replies()}, {"unknown", l->unknown_replies()}, {"malformed", l->bad_frames()}}}});
  return links;
}

}  // namespace hbeam::daemon
