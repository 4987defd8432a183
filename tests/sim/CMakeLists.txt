hbeam_add_test(test_sim
  SOURCES
    cell_params_test.cpp
    environment_test.cpp
    job_test.cpp
    observation_test.cpp
    reward_check_test.cpp
    yardstick_test.cpp
  LIBS hbeam::sim)
