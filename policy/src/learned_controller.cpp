#include "hbeam/policy/learned_controller.hpp"

#include "hbeam/policy/flush_denormals.hpp"

#include <utility>

namespace hbeam::policy {
namespace {

const ActorRecord& find_record(const Model& model, const std::string& name) {
  for (const auto& actor : model.actors) {
    if (actor.name == name) return actor;
  }
  throw ModelError("model has no actor named '" + name + "'");
}

void check_actor(const Model& model, const std::string& name, std::size_t observation_size) {
  const ActorRecord& actor = find_record(model, name);
  if (actor.config.trunk.input_dim != static_cast<Index>(observation_size)) {
    throw ModelError("actor '" + name + "' takes " + std::to_string(actor.config.trunk.input_dim) +
                     " inputs but the cell's observation has " + std::to_string(observation_size));
  }
  if (actor.config.action_dim != 1) {
    throw ModelError("actor '" + name + "' has " + std::to_string(actor.config.action_dim) +
                     " action dimensions, the cell needs 1");
  }
}

const Model& checked(const Model& model) {
  if (model.obs_layout_version != static_cast<std::uint32_t>(sim::kObservationLayoutVersion)) {
    throw ModelError("model was trained on observation layout " + std::to_string(model.obs_layout_version) +
                     ", this build uses layout " + std::to_string(sim::kObservationLayoutVersion));
  }
  check_actor(model, kGripperActor, sim::kGripperObservationSize);
  check_actor(model, kWelderActor, sim::kWelderObservationSize);
  return model;
}

}  // namespace

std::string algorithm_name(const Model& model) {
  for (const auto& actor : model.actors) {
    if (!actor.config.trunk.recurrent) return "mappo";
  }
  return "rmappo";
}

LearnedController::LearnedController(const Model& model, std::string name)
    : name_(std::move(name)), runtime_(checked(model)) {
  agents_[sim::kGripper] = runtime_.add_agent(kGripperActor);
  for (std::size_t w = sim::kW1; w <= sim::kW4; ++w) agents_[w] = runtime_.add_agent(kWelderActor);
  status_.fill(ActStatus::ok);
}

std::unique_ptr<LearnedController> LearnedController::from_file(const std::filesystem::path& path) {
  const Model model = load_model(path);
  try {
    return std::make_unique<LearnedController>(model, algorithm_name(model));
  } catch (const ModelError& e) {
    throw ModelError(path.string() + ": " + e.what());
  }
}

void LearnedController::reset(const sim::CellParams&, const sim::Job&, const sim::CellState&) {
  runtime_.reset_all();
  status_.fill(ActStatus::ok);
}

void LearnedController::decide(const sim::CellParams& params, const sim::Job& job,
                               const sim::CellState& state, sim::Actions& actions) noexcept {
  const FlushDenormals flush;
  // Every agent steps its network every timestep, masked or not, exactly as in training.
  for (std::size_t a = 0; a < sim::kAgentCount; ++a) {
    const std::span<float> obs =
        a == sim::kGripper ? std::span<float>(gripper_obs_) : std::span<float>(welder_obs_);
    sim::build_observation(params, job, state, a, obs);
    float action = 0.0f;
    status_[a] = runtime_.act(agents_[a], obs, std::span<float>(&action, 1));
    actions[a] = status_[a] == ActStatus::ok ? static_cast<double>(action) : 0.0;
  }
  // The same separation guard as in training: the network never drives track mates together.
  (void)sim::shield_actions(params, job, state, actions);
}

}  // namespace hbeam::policy
