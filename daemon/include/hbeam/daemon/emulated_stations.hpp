#pragma once
/// @file The five emulated stations of `hbeamd --emulate`, hbeam-bench tick and the daemon tests, built
/// in one place from a DaemonConfig: roles and ids from its stations, step_dt, time scale and the grip,
/// rivet and weld lengths from its cell, on 127.0.0.1.

#include "hbeam/station/detail/asio.hpp"  // first: see there

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <thread>
#include <vector>

#include "hbeam/daemon/daemon_config.hpp"
#include "hbeam/sim/cell_state.hpp"
#include "hbeam/station/station_config.hpp"

namespace hbeam::station {
class StationServer;
class StationModel;
}

namespace hbeam::daemon {

/// The station configuration of config.stations[i] as an emulated station of config's cell.
[[nodiscard]] station::StationConfig emulated_station_config(const DaemonConfig& config, std::size_t i);

/// Station i bound on 127.0.0.1:port (0: ephemeral) on io; not started. Throws boost::system::system_error
/// when the port cannot be bound.
[[nodiscard]] std::unique_ptr<station::StationServer> make_emulated_station(boost::asio::io_context& io,
                                                                            const DaemonConfig& config,
                                                                            std::size_t i, std::uint16_t port = 0);

/// The five, in config.stations order, bound on ephemeral ports on io; not started.
[[nodiscard]] std::vector<std::unique_ptr<station::StationServer>> make_emulated_stations(
    boost::asio::io_context& io, const DaemonConfig& config);

/// The five on their own io_context and thread, like separate machines: started at construction,
/// stopped and joined at destruction; the thread runs SCHED_FIFO when config.realtime_priority asks.
/// For benchmarks and tests that run a Cell or a Daemon against
/// stations they control.
class EmulatedStations {
 public:
  /// Binds and starts the five and their thread.
  explicit EmulatedStations(const DaemonConfig& config);
  /// Stops the stations and joins their thread.
  ~EmulatedStations();
  EmulatedStations(const EmulatedStations&) = delete;
  EmulatedStations& operator=(const EmulatedStations&) = delete;

  /// The five endpoints, in config.stations order.
  [[nodiscard]] std::array<boost::asio::ip::tcp::endpoint, sim::kAgentCount> endpoints() const;
  /// Station i's endpoint.
  [[nodiscard]] boost::asio::ip::tcp::endpoint endpoint(std::size_t i) const;
  /// Station i's port.
  [[nodiscard]] std::uint16_t port(std::size_t i) const;
  /// Points config's stations at these (host 127.0.0.1 and their ports).
  void apply_to(DaemonConfig& config) const;
  /// Station i's server (its counters are readable from any thread, its model only on the stations' thread).
  [[nodiscard]] station::StationServer& server(std::size_t i);
  /// Station i goes away: its sessions close as when it loses power. Idempotent.
  void stop(std::size_t i);
  /// Station i powered on again on the same port: a fresh station (the stopped one is kept until
  /// destruction: destroying it while the io_context runs is not allowed).
  void restart(std::size_t i);
  /// Times station i's watchdog dropped it to SAFE, read on the stations' thread (0 if that takes over 2 s).
  [[nodiscard]] std::uint64_t watchdog_trips(std::size_t i);
  /// Steps station i ran a whole period or more late (the machine stalled), read as watchdog_trips.
  [[nodiscard]] std::uint64_t catch_up_steps(std::size_t i);

 private:
  std::uint64_t read_model(std::size_t i, std::uint64_t (*read)(const station::StationModel&));

  DaemonConfig config_;
  boost::asio::io_context io_;
  std::vector<std::unique_ptr<station::StationServer>> servers_;
  std::vector<std::unique_ptr<station::StationServer>> stopped_;
  std::array<std::uint16_t, sim::kAgentCount> ports_{};
  std::thread thread_;
};

}  // namespace hbeam::daemon
