hbeam_add_test(test_daemon
  SOURCES
    daemon_config_test.cpp
    production_record_test.cpp
    daemon_integration_test.cpp
    hbeamd_process_test.cpp
    twin_server_test.cpp
    web_server_test.cpp
    web_daemon_test.cpp
    station_fault_test.cpp
    line_framer_test.cpp
    outbound_queue_test.cpp
    station_link_test.cpp
    fault_proxy.cpp fault_proxy_test.cpp fault_scenarios_test.cpp crash_loop_test.cpp
    log_registry_first.cpp
    access_test.cpp safety_random_test.cpp
    production_cycle_test.cpp
    safety_guard_test.cpp
    step_phase_test.cpp
    controller_selector_test.cpp
    live_sweep_test.cpp
    progress_supervisor_test.cpp
    station_clock_test.cpp
    active_job_test.cpp
    job_journal_test.cpp
    wal_syncer_test.cpp
  LIBS hbeam::clients hbeam::daemon SQLite::SQLite3)
add_dependencies(test_daemon hbeamd)
target_compile_definitions(test_daemon PRIVATE HBEAMD_PATH="$<TARGET_FILE:hbeamd>"
                                               HBEAM_MODELS_DIR="${PROJECT_SOURCE_DIR}/models")
