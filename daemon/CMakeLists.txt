# hbeamd: the master-station daemon. Station links, control loop, safety, production record, status
# server. Uses every module below it; Boost, SQLite and libsystemd are found in
# cmake/HbeamDependencies.cmake with the rest.

# Heaviest first: ninja starts jobs in this order, so the 40 s web server is not the last one left
# running on one core while the other waits (docs: README's Set-up, where the build's time goes).
hbeam_add_module(daemon
  SOURCES
    src/web_server.cpp
    src/cell.cpp
    src/active_job.cpp
    src/cell_counters.cpp
    src/job_journal.cpp
    src/wal_syncer.cpp
    src/twin_server.cpp
    src/controller_selector.cpp
    src/latency_ring.cpp
    src/safety_guard.cpp
    src/station_bank.cpp
    src/step_phase.cpp
    src/control_protocol.cpp
    src/daemon.cpp
    src/daemon_config.cpp
    src/emulated_stations.cpp
    src/line_framer.cpp
    src/lookahead_worker.cpp
    src/mqtt_edge_node.cpp
    src/production_cycle.cpp
    src/station_clock.cpp
    src/realtime.cpp
    src/progress_supervisor.cpp
    src/production_record.cpp
    src/record_reader.cpp
    src/server_guard.cpp
    src/station_link.cpp
    src/status_server.cpp
    src/stream_server.cpp
    src/telemetry_ticker.cpp
    src/prometheus.cpp
  PUBLIC_DEPS hbeam::sim hbeam::policy_runtime hbeam::station hbeam::sparkplug hbeam::mqtt nlohmann_json::nlohmann_json
              Boost::headers
              Threads::Threads
  PRIVATE_DEPS SQLite::SQLite3 PkgConfig::LIBSYSTEMD spdlog::spdlog hbeam::clients)

# A build-tree hbeamd serves the repository's web/ when no web_root is configured (daemon_config.hpp).
target_compile_definitions(hbeam_daemon PRIVATE HBEAM_SOURCE_WEB_DIR="${PROJECT_SOURCE_DIR}/web")

add_executable(hbeamd src/main.cpp)
target_link_libraries(hbeamd PRIVATE hbeam::daemon spdlog::spdlog hbeam::options)

# libFuzzer harnesses for the configuration loader and the status/control request handler: clang
# only. The module libraries carry the instrumentation (cmake/HbeamOptions.cmake).
if(HBEAM_BUILD_FUZZERS AND CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  foreach(fuzzer config_fuzzer control_request_fuzzer)
    add_executable(${fuzzer} fuzz/${fuzzer}.cpp)
    target_link_options(${fuzzer} PRIVATE -fsanitize=fuzzer)
    target_link_libraries(${fuzzer} PRIVATE hbeam::daemon hbeam::options)
  endforeach()
endif()
