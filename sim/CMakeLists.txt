hbeam_add_module(sim
  SOURCES
    src/cell_params.cpp
    src/cell_rules.cpp
    src/controller.cpp
    src/environment.cpp
    src/evaluation.cpp
    src/fixed_policy.cpp
    src/job.cpp
    src/job_generator.cpp
    src/observation.cpp
    src/planner.cpp
  PUBLIC_DEPS nlohmann_json::nlohmann_json Threads::Threads)
