hbeam_add_test(test_station
  SOURCES
    arm_trajectory_test.cpp
    request_dispatcher_test.cpp
    station_client_test.cpp
    station_config_test.cpp
    station_model_test.cpp
    station_server_test.cpp
  LIBS hbeam::station)
