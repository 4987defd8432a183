hbeam_add_module(sim
  SOURCES
    src/cell_params.cpp
    src/cell_rules.cpp
    src/controller.cpp
    src/environment.cpp
    src/evaluation.cpp
    src/fixed_policy.cpp
    src/lowest_first_policy.cpp
    src/job.cpp
    src/job_generator.cpp
    src/observation.cpp
    src/planner.cpp
    src/reward_check.cpp
  PUBLIC_DEPS nlohmann_json::nlohmann_json Threads::Threads)

# libFuzzer harnesses for the job-file and cell-parameter loaders: clang only. The sim sources are
# compiled into each harness so that they carry the fuzzer's instrumentation and sanitizers.
if(HBEAM_BUILD_FUZZERS AND CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  file(GLOB hbeam_sim_fuzz_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
  foreach(fuzzer job_file_fuzzer cell_params_fuzzer)
    add_executable(${fuzzer} fuzz/${fuzzer}.cpp ${hbeam_sim_fuzz_sources})
    target_include_directories(${fuzzer} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/include)
    target_compile_options(${fuzzer} PRIVATE -g -fsanitize=fuzzer,address,undefined
                                             -fno-sanitize-recover=undefined)
    target_link_options(${fuzzer} PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_libraries(${fuzzer} PRIVATE nlohmann_json::nlohmann_json Threads::Threads hbeam::options)
  endforeach()
endif()
