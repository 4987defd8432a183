# hbeamd: the master-station daemon. Station links, control loop, safety, production record, status
# server. Uses every module below it; the top-level CMake does not find Boost, SQLite or libsystemd.
find_package(Boost 1.81 REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBSYSTEMD REQUIRED IMPORTED_TARGET libsystemd)

hbeam_add_module(daemon
  SOURCES
    src/cell.cpp
    src/daemon.cpp
    src/daemon_config.cpp
    src/production_record.cpp
    src/station_link.cpp
    src/status_server.cpp
    src/twin_server.cpp
  PUBLIC_DEPS hbeam::sim hbeam::policy hbeam::station nlohmann_json::nlohmann_json Boost::headers
              Threads::Threads
  PRIVATE_DEPS SQLite::SQLite3 PkgConfig::LIBSYSTEMD spdlog::spdlog)

add_executable(hbeamd src/main.cpp)
target_link_libraries(hbeamd PRIVATE hbeam::daemon spdlog::spdlog hbeam::options)
