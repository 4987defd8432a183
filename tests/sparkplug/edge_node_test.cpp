#include <gtest/gtest.h>

#include "hbeam/sparkplug/cell_metrics.hpp"
#include "hbeam/sparkplug/edge_node.hpp"

namespace hbeam::sparkplug {
namespace {

using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;

NodeSchema small_schema() {
  NodeSchema s;
  s.node.push_back({"State", DataType::kString, 0.0, true});
  s.node.push_back({"Eta", DataType::kDouble, 0.5, false});
  s.devices.push_back({"G", {{"Y", DataType::kDouble, 0.01, false}}});
  return s;
}

NodeValues small_values(std::string state, double eta, double y, bool online = true) {
  return NodeValues{{std::move(state), eta}, {{y}}, {online}};
}

Payload payload_of(const OutMessage& m) {
  DecodeResult d = decode(m.payload);
  EXPECT_TRUE(d.payload) << d.error;
  return d.payload.value_or(Payload{});
}

std::int64_t bd_seq_of(const OutMessage& m) {
  for (const auto& metric : payload_of(m).metrics)
    if (metric.name == kBdSeqMetric) return std::get<std::int64_t>(metric.value);
  ADD_FAILURE() << "no bdSeq in " << m.topic;
  return -1;
}

TEST(SparkplugEdgeNode, WillAndBirthCarryTheSessionsBdSeqAndBirthStartsAtSeqZero) {
  EdgeNode node("plant", "cell-1", small_schema());
  const OutMessage will = node.begin_session();
  EXPECT_EQ(will.topic, "spBv1.0/plant/NDEATH/cell-1");
  EXPECT_EQ(will.qos, 1);
  EXPECT_FALSE(will.retain);
  EXPECT_EQ(bd_seq_of(will), 0);
  EXPECT_FALSE(payload_of(will).seq);

  const auto birth = node.birth(small_values("idle", 0.0, 1.0), 42);
  ASSERT_EQ(birth.size(), 2U);
  EXPECT_EQ(birth[0].topic, "spBv1.0/plant/NBIRTH/cell-1");
  EXPECT_EQ(birth[1].topic, "spBv1.0/plant/DBIRTH/cell-1/G");
  const Payload nb = payload_of(birth[0]);
  EXPECT_EQ(nb.seq, 0U);
  EXPECT_EQ(nb.timestamp, 42U);
  EXPECT_EQ(bd_seq_of(birth[0]), 0);
  // bdSeq, the rebirth control, then the schema's metrics, each with name, alias and type.
  ASSERT_EQ(nb.metrics.size(), 4U);
  EXPECT_EQ(nb.metrics[1].name, kRebirthMetric);
  EXPECT_EQ(std::get<bool>(nb.metrics[1].value), false);
  EXPECT_EQ(nb.metrics[2].name, "State");
  EXPECT_EQ(nb.metrics[2].alias, node.node_alias(0));
  EXPECT_EQ(nb.metrics[2].datatype, DataType::kString);
  EXPECT_EQ(payload_of(birth[1]).seq, 1U);
  EXPECT_EQ(payload_of(birth[1]).metrics[0].alias, node.device_alias(0, 0));

  // A new session (a reconnect) has the next bdSeq in its will and its birth; seq starts again.
  node.session_lost();
  EXPECT_EQ(bd_seq_of(node.begin_session()), 1);
  const auto again = node.birth(small_values("idle", 0.0, 1.0), 43);
  EXPECT_EQ(bd_seq_of(again[0]), 1);
  EXPECT_EQ(payload_of(again[0]).seq, 0U);
  // A rebirth within the session keeps bdSeq.
  EXPECT_EQ(bd_seq_of(node.birth(small_values("idle", 0.0, 1.0), 44)[0]), 1);
}

TEST(SparkplugEdgeNode, AliasesAreUniqueAcrossTheNodeAndItsDevices) {
  EdgeNode node("g", "n", cell_schema());
  std::set<std::uint64_t> seen{1};  // the rebirth control
  for (std::size_t i = 0; i < kCellMetricCount; ++i) EXPECT_TRUE(seen.insert(node.node_alias(i)).second);
  for (std::size_t d = 0; d < kRobotDevices.size(); ++d)
    for (std::size_t i = 0; i < kRobotMetricCount; ++i) EXPECT_TRUE(seen.insert(node.device_alias(d, i)).second);
  for (std::size_t d = 0; d < kRobotDevices.size(); ++d) EXPECT_TRUE(seen.insert(node.device_rebirth_alias(d)).second);
}

TEST(SparkplugEdgeNode, ANewProcessContinuesTheLastProcesssBdSeqAndWrapsAt256) {
  // What hbeamd does with the bdSeq it kept: the first session of the new process takes the next one.
  EdgeNode node("plant", "cell-1", small_schema());
  node.set_next_bd_seq(255);
  EXPECT_EQ(bd_seq_of(node.begin_session()), 255);
  EXPECT_EQ(node.bd_seq(), 255U);
  EXPECT_EQ(bd_seq_of(node.birth(small_values("idle", 0.0, 1.0), 1)[0]), 255);
  node.session_lost();
  EXPECT_EQ(bd_seq_of(node.begin_session()), 0);  // 255 + 1 mod 256
  EXPECT_EQ(bd_seq_of(node.birth(small_values("idle", 0.0, 1.0), 2)[0]), 0);
  EdgeNode next("plant", "cell-1", small_schema());
  next.set_next_bd_seq(256 + 7);
  EXPECT_EQ(bd_seq_of(next.begin_session()), 7);
}

TEST(SparkplugEdgeNode, ADeviceRebirthRequestRepublishesThatDevicesBirthAlone) {
  EdgeNode node("g", "n", small_schema());
  (void)node.begin_session();
  EXPECT_FALSE(node.rebirth_device(small_values("idle", 0, 1.0), "G", 1));  // not born
  const auto birth = node.birth(small_values("idle", 0, 1.0), 1);
  ASSERT_EQ(birth.size(), 2U);
  // The DBIRTH offers Device Control/Rebirth (Boolean false) after the device's own metrics.
  const Payload db = payload_of(birth[1]);
  ASSERT_EQ(db.metrics.size(), 2U);
  EXPECT_EQ(db.metrics[1].name, kDeviceRebirthMetric);
  EXPECT_EQ(db.metrics[1].alias, node.device_rebirth_alias(0));
  EXPECT_EQ(db.metrics[1].datatype, DataType::kBoolean);
  EXPECT_EQ(std::get<bool>(db.metrics[1].value), false);

  const auto again = node.rebirth_device(small_values("idle", 0, 2.5), "G", 2);
  ASSERT_TRUE(again);
  EXPECT_EQ(again->topic, "spBv1.0/g/DBIRTH/n/G");
  const Payload p = payload_of(*again);
  EXPECT_EQ(p.seq, 2U);  // the session's seq goes on: no NBIRTH, bdSeq unchanged
  ASSERT_EQ(p.metrics.size(), 2U);
  EXPECT_EQ(p.metrics[0].name, "Y");
  EXPECT_EQ(std::get<double>(p.metrics[0].value), 2.5);
  // The birth is the new baseline: nothing to report by exception after it.
  EXPECT_TRUE(node.report(small_values("idle", 0, 2.5), 3, Clock::now()).empty());
  EXPECT_FALSE(node.rebirth_device(small_values("idle", 0, 2.5), "W9", 4));  // no such device
  (void)node.report(small_values("idle", 0, 2.5, false), 5, Clock::now());   // DDEATH
  EXPECT_FALSE(node.rebirth_device(small_values("idle", 0, 2.5, false), "G", 6));

  NodeSchema clash = small_schema();
  clash.devices[0].metrics.push_back({std::string(kDeviceRebirthMetric), DataType::kBoolean, 0.0, false});
  EXPECT_THROW(EdgeNode("g", "n", clash), std::invalid_argument);
}

TEST(SparkplugEdgeNode, SeqWrapsAfter255) {
  EdgeNode node("g", "n", small_schema(), ReportPolicy{milliseconds(0)});
  (void)node.begin_session();
  (void)node.birth(small_values("a", 0, 0), 1);  // seq 0 and 1
  auto t = Clock::now();
  std::uint64_t last = 1;
  for (int i = 0; i < 300; ++i) {
    const auto out = node.report(small_values(i % 2 == 0 ? "b" : "a", 0, 0), 1, t);
    ASSERT_EQ(out.size(), 1U);
    const std::uint64_t seq = payload_of(out[0]).seq.value();
    EXPECT_EQ(seq, (last + 1) % 256);
    last = seq;
  }
}

TEST(SparkplugEdgeNode, ReportsByExceptionWithDeadbandsRateCapAndUrgentChanges) {
  EdgeNode node("g", "n", small_schema(), ReportPolicy{milliseconds(100)});
  (void)node.begin_session();
  (void)node.birth(small_values("idle", 10.0, 1.0), 1);
  const auto t0 = Clock::now();
  // Inside every deadband: nothing.
  EXPECT_TRUE(node.report(small_values("idle", 10.4, 1.005), 2, t0).empty());
  // Out of the ETA's deadband: one NDATA with that metric only, by alias, no name, no datatype.
  auto out = node.report(small_values("idle", 11.0, 1.005), 3, t0);
  ASSERT_EQ(out.size(), 1U);
  EXPECT_EQ(out[0].topic, "spBv1.0/g/NDATA/n");
  Payload p = payload_of(out[0]);
  ASSERT_EQ(p.metrics.size(), 1U);
  EXPECT_TRUE(p.metrics[0].name.empty());
  EXPECT_FALSE(p.metrics[0].datatype);
  EXPECT_EQ(p.metrics[0].alias, node.node_alias(1));
  EXPECT_EQ(std::get<double>(p.metrics[0].value), 11.0);
  // Another non-urgent change within the cap: held...
  EXPECT_TRUE(node.report(small_values("idle", 12.0, 1.005), 4, t0 + milliseconds(50)).empty());
  // ...an urgent one goes at once, and takes the held change with it.
  out = node.report(small_values("running", 12.0, 1.005), 5, t0 + milliseconds(60));
  ASSERT_EQ(out.size(), 1U);
  p = payload_of(out[0]);
  ASSERT_EQ(p.metrics.size(), 2U);
  EXPECT_EQ(std::get<std::string>(p.metrics[0].value), "running");
  // The device's change past its deadband, after the cap: a DDATA.
  out = node.report(small_values("running", 12.0, 1.02), 6, t0 + milliseconds(200));
  ASSERT_EQ(out.size(), 1U);
  EXPECT_EQ(out[0].topic, "spBv1.0/g/DDATA/n/G");
  // The deadband is against what was last sent, so a slow drift is still reported.
  EXPECT_TRUE(node.report(small_values("running", 12.0, 1.025), 7, t0 + milliseconds(400)).empty());
  EXPECT_EQ(node.report(small_values("running", 12.0, 1.031), 8, t0 + milliseconds(500)).size(), 1U);
}

TEST(SparkplugEdgeNode, ADeviceOfflineGetsDdeathAndItsReturnADbirth) {
  EdgeNode node("g", "n", small_schema());
  (void)node.begin_session();
  ASSERT_EQ(node.birth(small_values("idle", 0, 1.0, false), 1).size(), 1U);  // no DBIRTH while offline
  auto out = node.report(small_values("idle", 0, 1.0, true), 2, Clock::now());
  ASSERT_EQ(out.size(), 1U);
  EXPECT_EQ(out[0].topic, "spBv1.0/g/DBIRTH/n/G");
  out = node.report(small_values("idle", 0, 1.0, false), 3, Clock::now());
  ASSERT_EQ(out.size(), 1U);
  EXPECT_EQ(out[0].topic, "spBv1.0/g/DDEATH/n/G");
  EXPECT_TRUE(payload_of(out[0]).seq);
  EXPECT_TRUE(node.report(small_values("idle", 0, 5.0, false), 4, Clock::now()).empty());
}

TEST(SparkplugEdgeNode, NothingIsReportedBeforeBirthAndReportNowIgnoresTheCap) {
  EdgeNode node("g", "n", small_schema(), ReportPolicy{milliseconds(10000)});
  (void)node.begin_session();
  EXPECT_TRUE(node.report(small_values("x", 0, 0), 1, Clock::now()).empty());
  EXPECT_FALSE(node.report_now(small_values("x", 0, 0), {0}, 1));
  (void)node.birth(small_values("x", 0, 0), 1);
  const auto now = node.report_now(small_values("y", 1.0, 0), {0, 1}, 2);
  ASSERT_TRUE(now);
  EXPECT_EQ(payload_of(*now).metrics.size(), 2U);
  EXPECT_TRUE(node.report(small_values("y", 1.0, 0), 3, Clock::now()).empty());  // already reported
}

OutMessage command(const EdgeNode& node, std::vector<Metric> metrics, std::string device = {}) {
  Payload p;
  p.timestamp = 1;
  p.metrics = std::move(metrics);
  return OutMessage{make_topic(device.empty() ? MessageType::kNCmd : MessageType::kDCmd, node.group(), node.node(), device),
                    encode(p)};
}

Metric by_name(std::string name, MetricValue v) {
  Metric m;
  m.name = std::move(name);
  m.value = std::move(v);
  return m;
}

TEST(SparkplugEdgeNode, ReadsCommandsByNameOrAliasAndTheRebirthRequest) {
  EdgeNode node("g", "n", cell_schema());
  std::string error;
  Metric rebirth;
  rebirth.alias = 1;
  rebirth.value = true;
  auto cmd = node.read_command(command(node, {rebirth}).topic, command(node, {rebirth}).payload, error);
  ASSERT_TRUE(cmd) << error;
  EXPECT_TRUE(cmd->rebirth);
  EXPECT_TRUE(cmd->metrics.empty());

  Metric start;
  start.alias = node.node_alias(kCmdJobStart);
  start.value = std::string(R"({"count": 3, "seed": 9})");
  const OutMessage msg = command(node, {start, by_name("Command/Id", std::string("c-1")),
                                        by_name("Command/Token", std::string("secret"))});
  cmd = node.read_command(msg.topic, msg.payload, error);
  ASSERT_TRUE(cmd) << error;
  const auto cc = read_cell_command(cmd->metrics, error);
  ASSERT_TRUE(cc) << error;
  EXPECT_EQ(cc->cmd, "job.start");
  EXPECT_EQ(cc->id, "c-1");
  EXPECT_EQ(cc->token, "secret");
  EXPECT_EQ(cc->job_json, R"({"count": 3, "seed": 9})");

  Metric unknown;
  unknown.alias = 9999;
  unknown.value = true;
  EXPECT_FALSE(node.read_command(command(node, {unknown}).topic, command(node, {unknown}).payload, error));
  EXPECT_NE(error.find("9999"), std::string::npos);
  EXPECT_FALSE(node.read_command("spBv1.0/g/NCMD/other", msg.payload, error));
  EXPECT_FALSE(node.read_command("spBv1.0/g/NDATA/n", msg.payload, error));
  EXPECT_FALSE(node.read_command(msg.topic, "\xff\xff", error));
}

TEST(SparkplugEdgeNode, ReadsADeviceCommandsRebirthByNameOrAliasAndKeepsItsWrites) {
  EdgeNode node("g", "n", cell_schema());
  std::string error;
  Metric by_alias;
  by_alias.alias = node.device_rebirth_alias(2);
  by_alias.value = true;
  for (const Metric& m : {by_alias, by_name(std::string(kDeviceRebirthMetric), true)}) {
    const OutMessage msg = command(node, {m}, "W2");
    EXPECT_EQ(msg.topic, "spBv1.0/g/DCMD/n/W2");
    const auto cmd = node.read_command(msg.topic, msg.payload, error);
    ASSERT_TRUE(cmd) << error;
    EXPECT_TRUE(cmd->rebirth);
    EXPECT_EQ(cmd->device, "W2");
    EXPECT_TRUE(cmd->metrics.empty());
  }
  // A write to a device metric comes out as a metric (the daemon refuses it); another device's rebirth
  // alias names nothing of this one; Node Control/Rebirth is not a device's.
  Metric y;
  y.alias = node.device_alias(2, kRobotY);
  y.value = 3.0;
  OutMessage msg = command(node, {y}, "W2");
  auto cmd = node.read_command(msg.topic, msg.payload, error);
  ASSERT_TRUE(cmd) << error;
  EXPECT_FALSE(cmd->rebirth);
  ASSERT_EQ(cmd->metrics.size(), 1U);
  EXPECT_EQ(cmd->metrics[0].name, "Y");
  Metric other = by_alias;
  other.alias = node.device_rebirth_alias(1);
  msg = command(node, {other}, "W2");
  EXPECT_FALSE(node.read_command(msg.topic, msg.payload, error));
  msg = command(node, {by_name(std::string(kRebirthMetric), true)}, "W2");
  cmd = node.read_command(msg.topic, msg.payload, error);
  ASSERT_TRUE(cmd) << error;
  EXPECT_FALSE(cmd->rebirth);
  EXPECT_EQ(cmd->metrics.size(), 1U);
  msg = command(node, {by_alias}, "W7");
  EXPECT_FALSE(node.read_command(msg.topic, msg.payload, error));
  EXPECT_NE(error.find("W7"), std::string::npos) << error;
}

TEST(SparkplugCellCommand, ExactlyOneCommandWithTheRightTypes) {
  std::string error;
  auto c = read_cell_command({by_name("Command/Estop", std::string("smoke"))}, error);
  ASSERT_TRUE(c) << error;
  EXPECT_EQ(c->cmd, "estop");
  EXPECT_EQ(c->reason, "smoke");
  c = read_cell_command({by_name("Command/Pause", true), by_name("Command/Id", std::string("p"))}, error);
  ASSERT_TRUE(c) << error;
  EXPECT_EQ(c->cmd, "job.pause");
  EXPECT_FALSE(read_cell_command({}, error));
  EXPECT_FALSE(read_cell_command({by_name("Command/Pause", true), by_name("Command/Resume", true)}, error));
  EXPECT_FALSE(read_cell_command({by_name("Command/Pause", false)}, error));
  EXPECT_FALSE(read_cell_command({by_name("Command/Job Start", std::int64_t{3})}, error));
  EXPECT_FALSE(read_cell_command({by_name("Cell/State", std::string("idle"))}, error));
  EXPECT_NE(error.find("Cell/State"), std::string::npos);
}

TEST(SparkplugCellMetrics, TheSampleFillsTheSchemasValuesAndARobotWithoutLinkIsOffline) {
  const NodeSchema schema = cell_schema();
  EdgeNode node("g", "n", schema);
  NodeValues v = initial_cell_values();
  CellSample s;
  s.state.set("running");
  s.job_id = 12;
  s.plates_total = 8;
  s.robots[1].link_up = true;
  s.robots[1].y = 2.5;
  s.robots[1].state.set("OPERATIONAL");
  fill_values(s, v);
  (void)node.begin_session();
  const auto birth = node.birth(v, 1);  // throws if the values do not match the schema
  ASSERT_EQ(birth.size(), 2U);          // NBIRTH and W1's DBIRTH only
  EXPECT_EQ(birth[1].topic, "spBv1.0/g/DBIRTH/n/W1");
  EXPECT_EQ(std::get<std::string>(v.node[kCellState]), "running");
  EXPECT_EQ(std::get<std::int64_t>(v.node[kJobId]), 12);
  EXPECT_EQ(std::get<double>(v.devices[1][kRobotY]), 2.5);
  FixedText<4> cut;
  cut.set("abcdef");
  EXPECT_EQ(cut.view(), "abc");
}

}  // namespace
}  // namespace hbeam::sparkplug
