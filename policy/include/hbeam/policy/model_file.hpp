#pragma once

// Versioned binary model file: a list of named actor networks plus, optionally, the critic.
//
// Layout (all integers and floats little-endian; f32/f64 are IEEE-754):
//   header, 32 bytes
//     char[8] magic "HBPOLMDL"
//     u32     format version (kModelFormatVersion)
//     u32     observation layout version (supplied by the caller; checked on load if asked)
//     u64     file length in bytes, checksum included
//     u32     actor count (<= kMaxActors)
//     u32     flags: bit 0 = critic present, other bits zero
//   networks: every actor, then the critic if present; each:
//     u32 kind (1 actor, 2 critic); u32 name length (1..64) + name bytes
//     trunk: u32 input_dim; u32 layer count L; u32 width[L]; u8 layer_norm; u8 activation
//            (0 relu, 1 tanh); u8 recurrent; u8 reserved = 0; u32 rnn_hidden;
//            f64 input_std_floor (version 3 on, in [0, 1e6]; version 1 and 2 files: 0, the
//            normalisation they were trained with)
//     actor:  u32 action_dim; f64 log_std_init; f64 log_std_min; f64 log_std_max;
//             u32 output (version 2 on: 0 the mean, 1 tanh of the mean; version 1 files: the mean)
//     critic: u32 value_count
//     input statistics: f64 count; f64 mean[input_dim]; f64 var[input_dim]
//     critic: u32 value-norm present (0/1); if 1: u32 dim; f64 beta; f64 epsilon;
//             u32 per_element_update; f64 running_mean[dim]; f64 running_mean_sq[dim];
//             f64 debiasing_term[dim]
//     u64 parameter count (must equal the count the shapes imply); f32 parameters[count] in
//         the network's flat layout (networks.hpp)
//   trailer: u32 CRC-32 (IEEE 802.3 / zlib polynomial) of every preceding byte.
// Weights are stored as float32, the runtime's precision: a float network round-trips
// exactly, a double network is rounded once.

#include <cstdint>
#include <filesystem>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "hbeam/policy/networks.hpp"
#include "hbeam/policy/running_mean_std.hpp"
#include "hbeam/policy/value_norm.hpp"

namespace hbeam::policy {

/// Magic bytes at the start of every model file.
inline constexpr char kModelMagic[8] = {'H', 'B', 'P', 'O', 'L', 'M', 'D', 'L'};
/// Format version this build writes (and the newest it reads).
inline constexpr std::uint32_t kModelFormatVersion = 3;
/// Oldest format version this build reads (version 1 has no actor output field).
inline constexpr std::uint32_t kOldestModelFormatVersion = 1;
/// Actor output field: the action is the Gaussian mean.
inline constexpr std::uint32_t kOutputMean = 0;
/// Actor output field: the action is tanh of the mean.
inline constexpr std::uint32_t kOutputTanh = 1;
/// Most actor networks one file may hold.
inline constexpr std::uint32_t kMaxActors = 64;
/// Longest network name.
inline constexpr std::size_t kMaxNameLength = 64;

/// A model file that cannot be written or read; what() names the problem.
class ModelError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// One named actor network as stored.
struct ActorRecord {
  std::string name;              ///< e.g. "gripper", "welder"
  ActorConfig config;            ///< shapes
  RunningMeanStd input_stats;    ///< observation statistics
  std::vector<float> parameters;  ///< flat parameters
};

/// The critic as stored.
struct CriticRecord {
  std::string name = "critic";              ///< name
  CriticConfig config;                      ///< shapes
  RunningMeanStd input_stats;               ///< global-state statistics
  std::optional<ValueNormState> value_norm;  ///< value normaliser, when used
  std::vector<float> parameters;            ///< flat parameters
};

/// Contents of a model file.
struct Model {
  std::uint32_t obs_layout_version = 0;  ///< observation layout the networks were trained on
  std::vector<ActorRecord> actors;       ///< named actors (names unique)
  std::optional<CriticRecord> critic;    ///< critic, for resuming training / evaluation
};

/// Snapshot of an actor (parameters rounded to float).
template <typename T>
[[nodiscard]] ActorRecord make_actor_record(std::string name, const Actor<T>& actor);
/// Rebuilds an actor from a record (throws ModelError if the record is inconsistent).
template <typename T>
[[nodiscard]] Actor<T> make_actor(const ActorRecord& record);
/// Snapshot of a critic and, optionally, its value normaliser.
template <typename T>
[[nodiscard]] CriticRecord make_critic_record(const Critic<T>& critic,
                                              const ValueNorm* value_norm = nullptr);
/// Rebuilds a critic from a record (throws ModelError if the record is inconsistent).
template <typename T>
[[nodiscard]] Critic<T> make_critic(const CriticRecord& record);

/// Encodes a model (throws ModelError on an inconsistent or non-finite model).
[[nodiscard]] std::vector<std::uint8_t> serialize_model(const Model& model);
/// Decodes and fully validates a model; throws ModelError naming what is wrong. When
/// expected_obs_layout is given, a different observation layout version is refused.
[[nodiscard]] Model parse_model(std::span<const std::uint8_t> bytes,
                                std::optional<std::uint32_t> expected_obs_layout = std::nullopt);
/// Writes a model to `path` (via a temporary file and rename); throws ModelError.
void save_model(const Model& model, const std::filesystem::path& path);
/// Reads and validates a model file; throws ModelError (the message starts with the path).
[[nodiscard]] Model load_model(const std::filesystem::path& path,
                               std::optional<std::uint32_t> expected_obs_layout = std::nullopt);

/// CRC-32 (reflected polynomial 0xEDB88320, init and final xor 0xFFFFFFFF, as zlib).
[[nodiscard]] std::uint32_t crc32(std::span<const std::uint8_t> bytes) noexcept;

}  // namespace hbeam::policy
