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
