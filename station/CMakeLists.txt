# Emulated robot stations: the pure station model, its request dispatcher, the Asio TCP server and
# the master-side client. Uses the protocol module; never sim.
find_package(Boost 1.81 REQUIRED)

hbeam_add_module(station
  SOURCES
    src/arm_trajectory.cpp
    src/request_dispatcher.cpp
    src/station_client.cpp
    src/station_config.cpp
    src/station_model.cpp
    src/station_server.cpp
  PUBLIC_DEPS hbeam::protocol Boost::headers Threads::Threads
  PRIVATE_DEPS spdlog::spdlog)
