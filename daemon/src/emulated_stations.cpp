#include "hbeam/daemon/emulated_stations.hpp"

#include "hbeam/daemon/realtime.hpp"

#include <chrono>
#include <future>
#include <thread>
#include <utility>

#include "hbeam/station/station_model.hpp"
#include "hbeam/station/station_server.hpp"

namespace hbeam::daemon {

namespace asio = boost::asio;
using asio::ip::tcp;

station::StationConfig emulated_station_config(const DaemonConfig& config, std::size_t i) {
  const auto& s = config.stations.at(i);
  station::StationConfig sc = station::StationConfig::defaults(s.role, s.id);
  sc.time_scale = config.time_scale;
  sc.step_dt = config.cell.dt;
  sc.grip_steps = static_cast<std::uint16_t>(config.cell.grip_steps);
  sc.rivet_steps = static_cast<std::uint16_t>(config.cell.rivet_weld_steps);
  sc.weld_steps = static_cast<std::uint16_t>(config.cell.rivet_weld_steps);
  return sc;
}

std::unique_ptr<station::StationServer> make_emulated_station(asio::io_context& io, const DaemonConfig& config,
                                                              std::size_t i, std::uint16_t port) {
  return std::make_unique<station::StationServer>(io, emulated_station_config(config, i),
                                                  tcp::endpoint(asio::ip::make_address_v4("127.0.0.1"), port));
}

std::vector<std::unique_ptr<station::StationServer>> make_emulated_stations(asio::io_context& io,
                                                                            const DaemonConfig& config) {
  std::vector<std::unique_ptr<station::StationServer>> servers;
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) servers.push_back(make_emulated_station(io, config, i));
  return servers;
}

EmulatedStations::EmulatedStations(const DaemonConfig& config) : config_(config) {
  servers_ = make_emulated_stations(io_, config_);
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    ports_[i] = servers_[i]->local_endpoint().port();
    servers_[i]->start();
  }
  thread_ = std::thread([this] {
    // Stand-ins for machines with real-time controllers of their own, when the master is one too.
    if (config_.realtime_priority > 0) (void)enter_realtime(config_.realtime_priority);
    auto guard = asio::make_work_guard(io_);
    io_.run();
  });
}

EmulatedStations::~EmulatedStations() {
  for (auto& s : servers_) s->stop();
  for (auto& s : stopped_) s->stop();
  io_.stop();
  if (thread_.joinable()) thread_.join();
}

std::array<tcp::endpoint, sim::kAgentCount> EmulatedStations::endpoints() const {
  std::array<tcp::endpoint, sim::kAgentCount> eps;
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) eps[i] = endpoint(i);
  return eps;
}

tcp::endpoint EmulatedStations::endpoint(std::size_t i) const {
  return {asio::ip::make_address_v4("127.0.0.1"), ports_.at(i)};
}

std::uint16_t EmulatedStations::port(std::size_t i) const { return ports_.at(i); }

void EmulatedStations::apply_to(DaemonConfig& config) const {
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) {
    config.stations[i].host = "127.0.0.1";
    config.stations[i].port = ports_[i];
  }
}

station::StationServer& EmulatedStations::server(std::size_t i) { return *servers_.at(i); }

void EmulatedStations::stop(std::size_t i) { servers_.at(i)->stop(); }

void EmulatedStations::restart(std::size_t i) {
  servers_.at(i)->stop();
  // The old listener closes on the stations' thread, a little later: the port is bound again once
  // it is free (within 2 s), and the old server is kept until then, so station i is never missing.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(2);
  std::unique_ptr<station::StationServer> fresh;
  while (!fresh) {
    try {
      fresh = make_emulated_station(io_, config_, i, ports_[i]);
    } catch (const boost::system::system_error& e) {
      if (e.code() != asio::error::address_in_use || std::chrono::steady_clock::now() >= deadline) throw;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
  }
  stopped_.push_back(std::move(servers_[i]));
  servers_[i] = std::move(fresh);
  servers_[i]->start();
}

std::uint64_t EmulatedStations::read_model(std::size_t i, std::uint64_t (*read)(const station::StationModel&)) {
  auto p = std::make_shared<std::promise<std::uint64_t>>();
  auto f = p->get_future();
  station::StationServer* s = servers_.at(i).get();
  asio::post(io_, [s, p, read] { p->set_value(read(s->model())); });
  return f.wait_for(std::chrono::seconds(2)) == std::future_status::ready ? f.get() : 0;
}

std::uint64_t EmulatedStations::watchdog_trips(std::size_t i) {
  return read_model(i, [](const station::StationModel& m) { return m.watchdog_trips(); });
}

std::uint64_t EmulatedStations::catch_up_steps(std::size_t i) {
  return read_model(i, [](const station::StationModel& m) { return m.catch_up_steps(); });
}

}  // namespace hbeam::daemon
