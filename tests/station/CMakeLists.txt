hbeam_add_test(test_station
  SOURCES
    arm_trajectory_test.cpp
    request_dispatcher_test.cpp
    spec_golden_test.cpp
    station_client_test.cpp
    station_config_test.cpp
    station_model_test.cpp
    station_server_test.cpp
  LIBS hbeam::station)
# The spec's golden exchanges and tables are checked against protocol/README.md's own text.
target_compile_definitions(test_station PRIVATE
  HBEAM_PROTOCOL_README="${CMAKE_CURRENT_SOURCE_DIR}/../../protocol/README.md")
