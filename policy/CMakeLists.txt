hbeam_add_module(policy
  SOURCES
    src/actor_runtime.cpp
    src/advantage.cpp
    src/gru.cpp
    src/init.cpp
    src/layers.cpp
    src/learned_controller.cpp
    src/losses.cpp
    src/mappo_trainer.cpp
    src/model_file.cpp
    src/networks.cpp
    src/optimizers.cpp
    src/rng.cpp
    src/value_norm.cpp
  PUBLIC_DEPS Eigen3::Eigen hbeam::sim)

if(HBEAM_BUILD_BENCHMARKS)
  # Decision-latency measurement: a library function the daemon/tools can call, and a program.
  add_library(hbeam_policy_bench STATIC bench/decision_latency.cpp)
  add_library(hbeam::policy_bench ALIAS hbeam_policy_bench)
  target_include_directories(hbeam_policy_bench PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/bench)
  target_link_libraries(hbeam_policy_bench PUBLIC hbeam::policy PRIVATE hbeam::options)
  add_executable(hbeam-policy-bench bench/decision_bench_main.cpp)
  target_link_libraries(hbeam-policy-bench PRIVATE hbeam::policy_bench hbeam::options)
endif()
