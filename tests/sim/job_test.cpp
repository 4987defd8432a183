#include "hbeam/sim/job.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>

#include "hbeam/sim/cell_rules.hpp"
#include "hbeam/sim/job_generator.hpp"

namespace hbeam::sim {
namespace {

using ::testing::HasSubstr;

std::string error_of(std::string_view text) {
  return parse_jobs_text(text, CellParams{}).error;
}

TEST(JobFile, ParsesTheSpecExample) {
  const auto r =
      parse_jobs_text(R"({"plates": [{"side": 0, "y": 1.25}, {"side": 1, "y": 6.4}]})", CellParams{});
  ASSERT_TRUE(r.ok()) << r.error;
  ASSERT_EQ(r.jobs.size(), 1u);
  ASSERT_EQ(r.jobs[0].size(), 2u);
  EXPECT_EQ(r.jobs[0][0].side, 0);
  EXPECT_DOUBLE_EQ(r.jobs[0][0].y, 1.25);
  EXPECT_EQ(r.jobs[0][1].side, 1);
  EXPECT_DOUBLE_EQ(r.jobs[0][1].y, 6.4);
}

TEST(JobFile, ParsesAnArrayOfJobsAndRoundTrips) {
  const Job a = generate_job(6, 7, CellParams{});
  const Job b = generate_job(9, 8, CellParams{});
  const nlohmann::json json = nlohmann::json::array({a.to_json(), b.to_json()});
  const auto r = parse_jobs(json, CellParams{});
  ASSERT_TRUE(r.ok()) << r.error;
  ASSERT_EQ(r.jobs.size(), 2u);
  EXPECT_EQ(r.jobs[1].to_json(), b.to_json());
}

TEST(JobFile, BadPlatesAreRefusedByName) {
  EXPECT_THAT(error_of(R"({"plates": [{"side": 0, "y": 1.0}, {"side": 1, "y": 8.5}]})"),
              HasSubstr("plate 1: y = 8.5 is outside the beam [0, 8]"));
  EXPECT_THAT(error_of(R"({"plates": [{"side": 0, "y": -0.1}]})"), HasSubstr("plate 0: y = -0.1 is outside"));
  EXPECT_THAT(
      error_of(R"({"plates": [{"side": 0, "y": 2.0}, {"side": 1, "y": 2.1}, {"side": 0, "y": 2.15}]})"),
      HasSubstr("plate 2: 0.15 m from plate 0 on side 0"));
  EXPECT_THAT(error_of(R"({"plates": [{"side": 2, "y": 1.0}]})"),
              HasSubstr("plate 0: side must be 0 or 1 (got 2)"));
  EXPECT_THAT(error_of(R"({"plates": [{"side": "left", "y": 1.0}]})"),
              HasSubstr("plate 0: side must be 0 or 1"));
  EXPECT_THAT(error_of(R"({"plates": [{"side": 0}]})"), HasSubstr("plate 0: y must be a number"));
  EXPECT_THAT(error_of(R"({"plates": [{"side": 0, "y": 1, "z": 0}]})"),
              HasSubstr("plate 0: unknown key 'z'"));
  EXPECT_THAT(error_of(R"({"plates": []})"), HasSubstr("job has no plates"));
  EXPECT_THAT(error_of(R"({"plate": []})"), HasSubstr("unknown key 'plate'"));
  EXPECT_THAT(error_of(R"([{"plates": [{"side": 0, "y": 1}]}, {"plates": [{"side": 0, "y": 9}]}])"),
              HasSubstr("job 1: plate 0: y = 9"));
  EXPECT_THAT(error_of(R"({"plates": [{"side": 0, "y": 1.0)"), HasSubstr("not valid JSON"));
  EXPECT_THAT(error_of(""), HasSubstr("not valid JSON"));
  EXPECT_THAT(error_of("[]"), HasSubstr("empty"));
}

TEST(JobFile, PlatesExactlyAtTheSpacingAreAccepted) {
  // 1.45 - 1.25 is 0.19999999999999996 in binary: still the allowed 0.2.
  EXPECT_EQ(error_of(R"({"plates": [{"side": 0, "y": 1.25}, {"side": 0, "y": 1.45}]})"), "");
}

TEST(JobFile, MoreThan32PlatesAreRefused) {
  nlohmann::json plates = nlohmann::json::array();
  for (int i = 0; i < 33; ++i) plates.push_back({{"side", i % 2}, {"y", 0.5 * (i / 2)}});
  EXPECT_THAT(parse_jobs(nlohmann::json{{"plates", plates}}, CellParams{}).error,
              HasSubstr("job has 33 plates (maximum 32)"));
}

TEST(JobFile, FilesAreReadAndErrorsNameThem) {
  const std::string path = ::testing::TempDir() + "/hbeam_job_test.json";
  { std::ofstream(path) << R"({"plates": [{"side": 1, "y": 3.5}]})"; }
  const auto good = load_job_file(path, CellParams{});
  ASSERT_TRUE(good.ok()) << good.error;
  EXPECT_DOUBLE_EQ(good.jobs[0][0].y, 3.5);
  { std::ofstream(path) << R"({"plates": [{"side": 1, "y": 30}]})"; }
  EXPECT_THAT(load_job_file(path, CellParams{}).error, HasSubstr(path + ": plate 0"));
  std::remove(path.c_str());
  EXPECT_THAT(load_job_file(path, CellParams{}).error, HasSubstr("cannot open job file"));
}

TEST(Random, MatchesTheReferenceXoshiro256StarStar) {
  // Reference values from an independent implementation of SplitMix64 seeding and xoshiro256**.
  Random r(1);
  EXPECT_EQ(r.next(), 0xb3f2af6d0fc710c5ULL);
  EXPECT_EQ(r.next(), 0x853b559647364ceaULL);
  EXPECT_EQ(r.next(), 0x92f89756082a4514ULL);
}

TEST(Generator, IsDeterministicAndPlatformIndependent) {
  // The same reference implementation places generate_job(3, 42)'s plates here, to the last bit.
  const Job job = generate_job(3, 42, CellParams{});
  ASSERT_EQ(job.size(), 3u);
  EXPECT_EQ(job[0].side, 0);
  EXPECT_EQ(job[0].y, 3.031842005301349);
  EXPECT_EQ(job[1].side, 1);
  EXPECT_EQ(job[1].y, 7.397543562603101);
  EXPECT_EQ(job[2].side, 1);
  EXPECT_EQ(job[2].y, 6.15791568347394);
  EXPECT_EQ(generate_job(10, 5, CellParams{}).to_json(), generate_job(10, 5, CellParams{}).to_json());
  EXPECT_NE(generate_job(10, 5, CellParams{}).to_json(), generate_job(10, 6, CellParams{}).to_json());
}

TEST(Generator, RespectsSpacingRangeAndDistribution) {
  const CellParams p;
  int left = 0;
  int total = 0;
  double sum_y = 0.0;
  for (std::uint64_t seed = 0; seed < 500; ++seed) {
    const Job job = generate_group_job(10, seed, 3, p);
    ASSERT_EQ(check_job(job, p), std::nullopt);
    for (std::size_t i = 0; i < job.size(); ++i) {
      EXPECT_GE(job[i].y, 0.0);
      EXPECT_LE(job[i].y, 8.0);
      for (std::size_t j = 0; j < i; ++j) {
        if (job[i].side == job[j].side) {
          EXPECT_GE(std::abs(job[i].y - job[j].y), 0.2 - 1e-9);
        }
      }
      left += job[i].side == 0;
      sum_y += job[i].y;
      ++total;
    }
  }
  // 5000 plates: sides within 4 sigma of a fair coin (sigma ~ 35), mean y near L / 2.
  EXPECT_NEAR(left, total / 2, 140);
  EXPECT_NEAR(sum_y / total, 4.0, 0.15);
}

TEST(Generator, RefusesImpossibleRequests) {
  EXPECT_THROW((void)generate_job(0, 1, CellParams{}), ConfigError);
  EXPECT_THROW((void)generate_job(33, 1, CellParams{}), ConfigError);
}

}  // namespace
}  // namespace hbeam::sim
