#pragma once
/// @file The five station links (G, W1..W4) as one bank: bring-up, the read of every up link that
/// starts each control step, what each station last reported, enabling (OPERATIONAL) and stopping
/// them. It decides nothing: the Cell tells it what to send. Use it only from its executor's thread.

#include "hbeam/daemon/station_link.hpp"  // first: Asio headers

#include <array>
#include <chrono>
#include <cstddef>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "hbeam/daemon/daemon_config.hpp"
#include "hbeam/daemon/production_cycle.hpp"
#include "hbeam/daemon/prometheus.hpp"

namespace hbeam::daemon {

/// The five links and their last reads.
class StationBank {
 public:
  /// A link came up with the station's first state; restarted when the station's clock went back
  /// (it was restarted: a program it ran is lost, not done).
  using UpHandler = std::function<void(std::size_t station, const protocol::StateReply& state, bool restarted)>;
  /// A link that was up failed.
  using DownHandler = std::function<void(std::size_t station, std::error_code ec)>;
  /// Every read of a step answered (or failed).
  using ReadsDoneHandler = std::function<void()>;
  /// What read_all() did.
  enum class ReadStart {
    kStarted,   ///< reads sent to every up link; ReadsDoneHandler follows
    kInFlight,  ///< the previous step's reads are still out: nothing sent (an overrun)
    kNoLink,    ///< no link is up: nothing to read
  };

  /// Links to config's stations at endpoints; station round trips are observed into histograms.
  StationBank(boost::asio::any_io_executor ex, const DaemonConfig& config,
              const std::array<boost::asio::ip::tcp::endpoint, sim::kAgentCount>& endpoints,
              prometheus::CellHistograms& histograms);
  ~StationBank();
  StationBank(const StationBank&) = delete;
  StationBank& operator=(const StationBank&) = delete;

  /// Sets the handlers (before start()).
  void set_handlers(UpHandler up, DownHandler down, ReadsDoneHandler reads_done);
  /// Starts connecting every link.
  void start();
  /// Closes every link; nothing is called after.
  void stop();

  /// Sends a state read to every up link; the ReadsDoneHandler is called when all have answered.
  [[nodiscard]] ReadStart read_all();
  /// When the last read_all() sent its first read.
  [[nodiscard]] std::chrono::steady_clock::time_point read_started() const noexcept { return read_started_; }
  /// When station i answered the last read_all() (meaningful where read_ok()).
  [[nodiscard]] std::chrono::steady_clock::time_point read_answered(std::size_t i) const noexcept {
    return read_answered_[i];
  }
  /// True when every station was read in the last step (every link up and answering).
  [[nodiscard]] bool all_read() const noexcept;

  /// What each station last reported (on bring-up or in a step's read).
  [[nodiscard]] const std::array<protocol::StateReply, sim::kAgentCount>& live() const noexcept { return live_; }
  /// Which stations answered the last step's read.
  [[nodiscard]] const std::array<bool, sim::kAgentCount>& read_ok() const noexcept { return read_ok_; }
  /// The last reads as the production cycle takes them.
  [[nodiscard]] std::array<StationView, sim::kAgentCount> views() const noexcept;
  /// True once station i has been read at least once.
  [[nodiscard]] bool seen(std::size_t i) const noexcept { return seen_[i]; }
  /// True when station i's link is up.
  [[nodiscard]] bool up(std::size_t i) const noexcept { return links_[i]->up(); }
  /// Station i's link, to send it a command.
  [[nodiscard]] StationLink& link(std::size_t i) noexcept { return *links_[i]; }
  /// Station i's name.
  [[nodiscard]] const std::string& name(std::size_t i) const noexcept { return links_[i]->name(); }

  /// Asks station i for OPERATIONAL unless a request is already out; true when one was sent.
  bool enable(std::size_t i);
  /// Asks every up station that is not in FAULT for OPERATIONAL.
  void enable_all();
  /// Stop to every up station (and SAFE when to_safe, except to one in FAULT); a move or program
  /// queued and not yet sent is dropped on every link, up or down.
  void stop_all(bool to_safe);
  /// Fault reset to every station that reported FAULT.
  void reset_faults();
  /// Stop and SAFE to every up station; done is called (posted) when every SAFE is answered.
  void stop_and_safe_all(std::function<void()> done);
  /// Why the stations cannot run a job now (a link down, a station not read yet or in FAULT).
  [[nodiscard]] std::optional<std::string> not_ready_reason() const;
  /// The links' counters (frames sent, received and rejected by reason) as JSON, for metrics.
  [[nodiscard]] nlohmann::json links_json() const;

 private:
  boost::asio::any_io_executor ex_;
  std::array<std::unique_ptr<StationLink>, sim::kAgentCount> links_;
  std::array<protocol::StateReply, sim::kAgentCount> live_{};
  std::array<bool, sim::kAgentCount> read_ok_{};
  std::array<bool, sim::kAgentCount> seen_{};
  std::array<bool, sim::kAgentCount> op_requested_{};
  std::chrono::steady_clock::time_point read_started_{};
  std::array<std::chrono::steady_clock::time_point, sim::kAgentCount> read_answered_{};
  bool reads_in_flight_ = false;
  int pending_reads_ = 0;
  UpHandler on_up_;
  DownHandler on_down_;
  ReadsDoneHandler on_reads_done_;
};

}  // namespace hbeam::daemon
