#include <gtest/gtest.h>

#include <bit>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <string>
#include <vector>

#include "hbeam/policy/actor_runtime.hpp"
#include "hbeam/policy/model_file.hpp"
#include "model_fixture.hpp"

namespace hbeam::policy {
namespace {

using Bytes = std::vector<std::uint8_t>;

std::string parse_error(const Bytes& bytes, std::optional<std::uint32_t> layout = std::nullopt) {
  try {
    (void)parse_model(bytes, layout);
  } catch (const ModelError& e) {
    return e.what();
  }
  return "(accepted)";
}

void put_u32(Bytes& b, std::size_t at, std::uint32_t v) {
  for (std::size_t i = 0; i < 4; ++i) b[at + i] = static_cast<std::uint8_t>(v >> (8 * i));
}
void put_u64(Bytes& b, std::size_t at, std::uint64_t v) {
  for (std::size_t i = 0; i < 8; ++i) b[at + i] = static_cast<std::uint8_t>(v >> (8 * i));
}
// Recomputes the trailer so that a deliberately inconsistent body reaches the content checks.
void fix_crc(Bytes& b) {
  put_u32(b, b.size() - 4, crc32(std::span<const std::uint8_t>(b).first(b.size() - 4)));
}

// Offsets inside the first actor ("gripper", 2 MLP layers) of make_test_model().
struct FirstActorOffsets {
  static constexpr std::size_t kKind = 32;
  static constexpr std::size_t kName = kKind + 4;             // u32 length + 7 bytes
  static constexpr std::size_t kInputDim = kName + 4 + 7;
  static constexpr std::size_t kActivation = kInputDim + 4 + 4 + 2 * 4 + 1;
  static constexpr std::size_t kStdFloor = kActivation + 3 + 4;  // f64, format 3 on
  static constexpr std::size_t kActionDim = kStdFloor + 8;
  static constexpr std::size_t kOutput = kActionDim + 4 + 24;  // after the three f64 log-std bounds
  static constexpr std::size_t kStats = kOutput + 4;
  static constexpr std::size_t kParamCount = kStats + 8 + 16 * test::kGripperObs;
  static constexpr std::size_t kParams = kParamCount + 8;
};

TEST(Crc32, StandardCheckValue) {
  const char* s = "123456789";
  EXPECT_EQ(crc32({reinterpret_cast<const std::uint8_t*>(s), 9}), 0xCBF43926U);
  EXPECT_EQ(crc32({}), 0U);
}

TEST(ModelFile, OffsetsOfTheTestFixtureAreRight) {
  const Bytes b = serialize_model(test::make_test_model());
  EXPECT_EQ(std::memcmp(b.data(), "HBPOLMDL", 8), 0);
  EXPECT_EQ(b[FirstActorOffsets::kKind], 1);
  EXPECT_EQ(b[FirstActorOffsets::kName], 7);  // strlen("gripper")
  EXPECT_EQ(b[FirstActorOffsets::kInputDim], test::kGripperObs);
  EXPECT_EQ(b[FirstActorOffsets::kActionDim], 1);
  const auto model = test::make_test_model();
  std::uint64_t count = 0;
  std::memcpy(&count, b.data() + FirstActorOffsets::kParamCount, 8);  // little-endian host
  EXPECT_EQ(count, model.actors[0].parameters.size());
}

TEST(ModelFile, RoundTripPreservesEverything) {
  const Model m = test::make_test_model(7);
  const Model r = parse_model(serialize_model(m), 7);
  EXPECT_EQ(r.obs_layout_version, 7U);
  ASSERT_EQ(r.actors.size(), 2U);
  for (std::size_t i = 0; i < 2; ++i) {
    EXPECT_EQ(r.actors[i].name, m.actors[i].name);
    EXPECT_EQ(r.actors[i].config.trunk.hidden, m.actors[i].config.trunk.hidden);
    EXPECT_EQ(r.actors[i].config.trunk.recurrent, m.actors[i].config.trunk.recurrent);
    EXPECT_EQ(r.actors[i].config.action_dim, m.actors[i].config.action_dim);
    EXPECT_EQ(r.actors[i].config.log_std_min, m.actors[i].config.log_std_min);
    EXPECT_EQ(r.actors[i].parameters, m.actors[i].parameters);
    EXPECT_EQ(r.actors[i].input_stats.mean(), m.actors[i].input_stats.mean());
    EXPECT_EQ(r.actors[i].input_stats.var(), m.actors[i].input_stats.var());
    EXPECT_EQ(r.actors[i].input_stats.count(), m.actors[i].input_stats.count());
  }
  ASSERT_TRUE(r.critic.has_value());
  EXPECT_EQ(r.critic->config.value_count, 5);
  EXPECT_EQ(r.critic->parameters, m.critic->parameters);
  ASSERT_TRUE(r.critic->value_norm.has_value());
  EXPECT_EQ(r.critic->value_norm->running_mean, m.critic->value_norm->running_mean);
  EXPECT_EQ(r.critic->value_norm->debiasing_term, m.critic->value_norm->debiasing_term);
  EXPECT_EQ(serialize_model(r), serialize_model(m));
}

TEST(ModelFile, SaveLoadGivesBitIdenticalActions) {
  for (const bool recurrent : {true, false}) {
    const Model m = test::make_test_model(3, recurrent);
    const auto path = std::filesystem::temp_directory_path() /
                      ("hbeam_policy_roundtrip_" + std::to_string(recurrent) + ".model");
    save_model(m, path);
    const Model loaded = load_model(path, 3);
    std::filesystem::remove(path);
    ActorRuntime before(m);
    ActorRuntime after(loaded);
    const AgentId g0 = before.add_agent("gripper");
    const AgentId w0 = before.add_agent("welder");
    const AgentId g1 = after.add_agent("gripper");
    const AgentId w1 = after.add_agent("welder");
    Rng rng(5);
    for (int step = 0; step < 20; ++step) {
      std::vector<float> og(test::kGripperObs);
      std::vector<float> ow(test::kWelderObs);
      for (float& v : og) v = static_cast<float>(2.0 * rng.normal());
      for (float& v : ow) v = static_cast<float>(2.0 * rng.normal());
      float ag0 = 0;
      float ag1 = 0;
      float aw0[2];
      float aw1[2];
      ASSERT_EQ(before.act(g0, og, {&ag0, 1}), ActStatus::ok);
      ASSERT_EQ(after.act(g1, og, {&ag1, 1}), ActStatus::ok);
      ASSERT_EQ(before.act(w0, ow, aw0), ActStatus::ok);
      ASSERT_EQ(after.act(w1, ow, aw1), ActStatus::ok);
      EXPECT_EQ(std::bit_cast<std::uint32_t>(ag0), std::bit_cast<std::uint32_t>(ag1));
      EXPECT_EQ(std::bit_cast<std::uint32_t>(aw0[0]), std::bit_cast<std::uint32_t>(aw1[0]));
      EXPECT_EQ(std::bit_cast<std::uint32_t>(aw0[1]), std::bit_cast<std::uint32_t>(aw1[1]));
    }
    const auto h0 = before.hidden_state(w0);
    const auto h1 = after.hidden_state(w1);
    ASSERT_EQ(h0.size(), recurrent ? 12U : 0U);
    EXPECT_TRUE(std::equal(h0.begin(), h0.end(), h1.begin()));
  }
}

TEST(ModelFile, DoubleActorRoundTripsThroughFloat) {
  Actor<double> a(test::actor_config(4, 2, true), 9);
  const ActorRecord rec = make_actor_record("g", a);
  const Actor<double> back = make_actor<double>(rec);
  for (std::size_t i = 0; i < a.parameters().size(); ++i) {
    EXPECT_EQ(back.parameters()[i], static_cast<double>(static_cast<float>(a.parameters()[i])));
  }
}

TEST(ModelFile, RefusesCorruptedByte) {
  Bytes b = serialize_model(test::make_test_model());
  b[FirstActorOffsets::kParams + 40] ^= 0x10;
  EXPECT_NE(parse_error(b).find("checksum mismatch"), std::string::npos) << parse_error(b);
}

TEST(ModelFile, RefusesTruncatedAndPaddedFiles) {
  const Bytes good = serialize_model(test::make_test_model());
  Bytes cut(good.begin(), good.end() - 100);
  const std::string e = parse_error(cut);
  EXPECT_NE(e.find("file length mismatch"), std::string::npos) << e;
  EXPECT_NE(e.find("(truncated)"), std::string::npos) << e;
  Bytes padded = good;
  padded.push_back(0);
  EXPECT_NE(parse_error(padded).find("(trailing data)"), std::string::npos);
  EXPECT_NE(parse_error(Bytes(good.begin(), good.begin() + 20)).find("file too short"), std::string::npos);
}

TEST(ModelFile, RefusesWrongMagicVersionAndLayout) {
  const Bytes good = serialize_model(test::make_test_model(3));
  Bytes magic = good;
  magic[0] = 'X';
  EXPECT_NE(parse_error(magic).find("bad magic"), std::string::npos);
  Bytes version = good;
  put_u32(version, 8, 4);
  EXPECT_EQ(parse_error(version), "unsupported format version 4 (this build reads versions 1 to 3)");
  EXPECT_EQ(parse_error(good, 4),
            "observation layout version 3 does not match the expected version 4");
  EXPECT_EQ(parse_error(good, 3), "(accepted)");
}

TEST(ModelFile, RefusesInconsistentContentEvenWithAValidChecksum) {
  const Bytes good = serialize_model(test::make_test_model());
  const auto expected = test::make_test_model().actors[0].parameters.size();

  Bytes count = good;
  put_u64(count, FirstActorOffsets::kParamCount, expected + 1);
  fix_crc(count);
  EXPECT_EQ(parse_error(count), "actor 'gripper': parameter count " + std::to_string(expected + 1) +
                                    " does not match the network shapes (expected " +
                                    std::to_string(expected) + ")");

  Bytes nan = good;
  put_u32(nan, FirstActorOffsets::kParams + 4 * 5,
          std::bit_cast<std::uint32_t>(std::numeric_limits<float>::quiet_NaN()));
  fix_crc(nan);
  EXPECT_EQ(parse_error(nan), "actor 'gripper': non-finite parameter at index 5");

  Bytes output = good;
  put_u32(output, FirstActorOffsets::kOutput, 2);
  fix_crc(output);
  EXPECT_EQ(parse_error(output), "actor 'gripper': output 2 is neither the mean (0) nor tanh of it (1)");

  Bytes act = good;
  act[FirstActorOffsets::kActivation] = 7;
  fix_crc(act);
  EXPECT_EQ(parse_error(act), "actor 'gripper': unknown activation code 7");

  Bytes dim = good;
  put_u32(dim, FirstActorOffsets::kInputDim, 0);
  fix_crc(dim);
  EXPECT_EQ(parse_error(dim), "actor 'gripper': input_dim 0 out of range [1, 4096]");

  Bytes var = good;  // first variance entry of the input statistics
  put_u64(var, FirstActorOffsets::kStats + 8 + 8 * test::kGripperObs, std::bit_cast<std::uint64_t>(-1.0));
  fix_crc(var);
  EXPECT_EQ(parse_error(var), "actor 'gripper': negative input statistics variance");

  Bytes floor = good;
  put_u64(floor, FirstActorOffsets::kStdFloor, std::bit_cast<std::uint64_t>(-0.5));
  fix_crc(floor);
  EXPECT_EQ(parse_error(floor), "actor 'gripper': input_std_floor -0.500000 out of range [0, 1e6]");

  Bytes kind = good;
  put_u32(kind, FirstActorOffsets::kKind, 2);
  fix_crc(kind);
  EXPECT_EQ(parse_error(kind), "actor #0: network kind 2, expected an actor (1)");

  // A header that promises fewer actors leaves bytes the parser cannot place.
  Bytes fewer = good;
  put_u32(fewer, 24, 1);
  put_u32(fewer, 28, 0);
  fix_crc(fewer);
  EXPECT_NE(parse_error(fewer).find("unexpected bytes after the last network"), std::string::npos);
}

TEST(ModelFile, SaveRefusesBadModels) {
  Model m = test::make_test_model();
  m.actors[1].parameters[3] = std::numeric_limits<float>::infinity();
  try {
    (void)serialize_model(m);
    FAIL() << "accepted an infinite weight";
  } catch (const ModelError& e) {
    EXPECT_STREQ(e.what(), "actor 'welder': non-finite parameter at index 3");
  }
  Model dup = test::make_test_model();
  dup.actors[1].name = "gripper";
  EXPECT_THROW((void)serialize_model(dup), ModelError);
  Model shape = test::make_test_model();
  shape.actors[0].parameters.pop_back();
  EXPECT_THROW((void)serialize_model(shape), ModelError);
}

TEST(ModelFile, LoadNamesThePath) {
  const auto path = std::filesystem::temp_directory_path() / "hbeam_policy_missing.model";
  std::filesystem::remove(path);
  try {
    (void)load_model(path);
    FAIL() << "loaded a missing file";
  } catch (const ModelError& e) {
    EXPECT_NE(std::string(e.what()).find(path.string()), std::string::npos) << e.what();
  }
  const auto bad = std::filesystem::temp_directory_path() / "hbeam_policy_bad.model";
  {
    std::ofstream out(bad, std::ios::binary);
    out << "HBPOLMDL but not really a model file at all";
  }
  try {
    (void)load_model(bad);
    FAIL() << "loaded garbage";
  } catch (const ModelError& e) {
    EXPECT_NE(std::string(e.what()).find("hbeam_policy_bad.model: unsupported format version"),
              std::string::npos)
        << e.what();
  }
  std::filesystem::remove(bad);
}

}  // namespace
}  // namespace hbeam::policy
