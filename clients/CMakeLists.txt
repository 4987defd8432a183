# Client programs: each uses the modules' public headers only.

# hbeam::clients: the pieces the programs share, the command line (ArgWalker) and the blocking
# JSON-lines client (LineClient). It uses nothing of ours but the Asio shim, so hbeamd's command line
# and the tests use it too.
hbeam_add_module(clients
  SOURCES
    src/arg_walker.cpp
    src/line_client.cpp
  PUBLIC_DEPS nlohmann_json::nlohmann_json
  PRIVATE_DEPS hbeam::asio)

add_executable(hbeam-eval hbeam_eval_main.cpp)
target_link_libraries(hbeam-eval PRIVATE hbeam::clients hbeam::policy_runtime hbeam::sim hbeam::options)

if(HBEAM_BUILD_BENCHMARKS)
  add_executable(hbeam-bench-sim bench/sim_benchmark.cpp)
  target_link_libraries(hbeam-bench-sim PRIVATE hbeam::sim benchmark::benchmark hbeam::options)
endif()

add_executable(hbeam-train hbeam_train_main.cpp)
target_link_libraries(hbeam-train PRIVATE hbeam::clients hbeam::policy hbeam::options)

add_executable(hbeam-station hbeam_station_main.cpp)
target_link_libraries(hbeam-station PRIVATE hbeam::clients hbeam::station spdlog::spdlog hbeam::options)

if(HBEAM_BUILD_BENCHMARKS)
  # libmodbus (cmake/HbeamDependencies.cmake) is bench_rtt's anchor.
  add_executable(hbeam-bench hbeam_bench_main.cpp bench_rtt.cpp bench_tick.cpp)
  target_compile_definitions(hbeam-bench PRIVATE HBEAM_BENCH_NO_MAIN)
  target_link_libraries(hbeam-bench PRIVATE hbeam::clients hbeam::policy hbeam::station spdlog::spdlog
                                            PkgConfig::LIBMODBUS hbeam::options)
  target_link_libraries(hbeam-bench PRIVATE hbeam::daemon)
  # fanout: an in-process hbeamd with twin clients (a benchmark may use the daemon library).
  target_sources(hbeam-bench PRIVATE bench_fanout.cpp)
  # history: the same in-process hbeamd on a long record, with clients paging through its history.
  target_sources(hbeam-bench PRIVATE bench_history.cpp)
  # mqtt: the edge node's figures (messages/s, state change to subscriber, the step with and without
  # publishing) on an in-process hbeamd and Debian's mosquitto.
  target_sources(hbeam-bench PRIVATE bench_mqtt.cpp)
  target_link_libraries(hbeam-bench PRIVATE hbeam::daemon hbeam::mqtt hbeam::sparkplug nlohmann_json::nlohmann_json)
endif()

# hbeamctl: the operator's JSON-lines client of hbeamd (hbeam::clients' LineClient: no station library,
# no daemon internals).
add_executable(hbeamctl hbeamctl_main.cpp)
target_link_libraries(hbeamctl PRIVATE hbeam::clients nlohmann_json::nlohmann_json hbeam::options)

# hbeam-twin: the digital-twin client of hbeamd's twin stream (hbeam::clients' LineClient: no station
# library, no daemon internals).
add_executable(hbeam-twin hbeam_twin_main.cpp)
target_link_libraries(hbeam-twin PRIVATE hbeam::clients nlohmann_json::nlohmann_json hbeam::options)

# hbeam-report: the paper's comparison (docs/results.md and its gnuplot plots). Its pieces without the
# evaluation are a small library that tests/clients checks directly: the logs and the live tables
# (report_data), the comparison's model (report_model) and its rendering (report_markdown, report_plots).
add_library(hbeam_report_data STATIC report_data.cpp report_model.cpp report_markdown.cpp report_plots.cpp)
target_include_directories(hbeam_report_data PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(hbeam_report_data PUBLIC hbeam::clients hbeam::sim
                                        PRIVATE nlohmann_json::nlohmann_json hbeam::options)
# --live (report_live.cpp, live_cell.cpp) drives hbeamd child processes over the status port.
add_executable(hbeam-report hbeam_report_main.cpp report_live.cpp live_cell.cpp)
target_link_libraries(hbeam-report PRIVATE hbeam_report_data hbeam::clients hbeam::policy hbeam::sim
                                           nlohmann_json::nlohmann_json hbeam::options)

# hbeam-fleet: the plant's view of a Sparkplug B group (every cell live) and a job sent to an idle cell.
# It links the daemon library for its broker-address and secret-file rules only (daemon_config.hpp).
add_executable(hbeam-fleet hbeam_fleet_main.cpp)
target_link_libraries(hbeam-fleet PRIVATE hbeam::clients hbeam::mqtt hbeam::sparkplug hbeam::daemon nlohmann_json::nlohmann_json
                                          hbeam::options)

