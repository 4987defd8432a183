# Emulated robot stations: the pure station model, its request dispatcher, the Asio TCP server and
# the master-side client. Uses the protocol module; never sim.

# The Asio shim (hbeam/station/detail/asio.hpp: Asio's headers with GCC's false -Wnull-dereference
# silenced for their lines) as a header-only target of its own, under its own include root, so that
# a program that speaks to hbeamd over Asio (hbeamctl, hbeam-twin) links it and not the station library.
add_library(hbeam_asio INTERFACE)
add_library(hbeam::asio ALIAS hbeam_asio)
set_target_properties(hbeam_asio PROPERTIES EXPORT_NAME asio)
target_include_directories(hbeam_asio INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/asio/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_compile_features(hbeam_asio INTERFACE cxx_std_20)
# Asio is header-only; its scheduler and resolver run threads.
target_link_libraries(hbeam_asio INTERFACE Boost::headers Threads::Threads)

hbeam_add_module(station
  SOURCES
    src/arm_trajectory.cpp
    src/request_dispatcher.cpp
    src/station_client.cpp
    src/station_config.cpp
    src/station_model.cpp
    src/station_server.cpp
  PUBLIC_DEPS hbeam::protocol hbeam::asio
  PRIVATE_DEPS spdlog::spdlog)
# Installed for station drivers (cmake/install.cmake), which may link it into a shared library (a
# controller plugin): position-independent code.
set_target_properties(hbeam_station PROPERTIES POSITION_INDEPENDENT_CODE ON)
