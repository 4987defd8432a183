// hbeamd as a Sparkplug B edge node against Debian's mosquitto: the birth/data/death sequence (also
// decoded by Python's protobuf), rebirth, a broker killed mid-job, a broker down or refusing, hbeamd
// SIGKILLed, bdSeq kept across a restart (and a bdSeq file corrupt or unwritable), commands from the
// plant (NCMD): idempotent, token-checked, refused while the stations are down, and out of reach of a
// client the ACL does not allow; DCMD: a write to a robot refused, a device rebirth honoured.
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "hbeam/daemon/mqtt_edge_node.hpp"
#include "hbeam/sparkplug/cell_metrics.hpp"
#include "hbeam/sparkplug/edge_node.hpp"
#include "hbeam/sparkplug/host_view.hpp"
#include "hbeamd_process.hpp"
#include "mqtt_test_support.hpp"
#include "running_daemon.hpp"

namespace hbeam::mqtt::test {
namespace {

using namespace std::chrono_literals;
using daemon::DaemonConfig;
using daemon::test::LineClient;
using daemon::test::RunningDaemon;
using daemon::test::TempDir;
using sparkplug::MessageType;
namespace sp = hbeam::sparkplug;

constexpr const char* kGroup = "plant";

std::string write_credentials(const TempDir& dir, const std::string& line) {
  const std::string path = dir.file("mqtt.cred");
  std::ofstream(path) << line << "\n";
  ::chmod(path.c_str(), 0600);
  return path;
}

DaemonConfig cell_config(const TempDir& dir, const MosquittoBroker& broker, const std::string& node,
                         double time_scale = 20.0) {
  DaemonConfig c = daemon::test::emulated_config(dir, daemon::test::test_time_scale(time_scale));
  c.mqtt.broker = broker.address();
  c.mqtt.group = kGroup;
  c.mqtt.node = node;
  c.mqtt.keepalive_s = 5;
  c.mqtt.credentials_file = write_credentials(dir, "cell:cell-pass");
  c.mqtt.backoff_min = 50ms;
  c.mqtt.backoff_max = 500ms;
  c.db_full_sync = false;
  return c;
}

// hbeamd as a process (--emulate) on record db, edge node `node` of the test group on broker.
std::vector<std::string> hbeamd_args(const TempDir& dir, const MosquittoBroker& broker, const std::string& node,
                                     const std::string& db) {
  return {"--emulate", "--time-scale", "20", "--status-port", "0", "--twin-port", "0", "--web-port", "0",
          "--db", db, "--token-file", dir.file("token"), "--mqtt", broker.address(), "--mqtt-group", kGroup,
          "--mqtt-node", node, "--mqtt-credentials", write_credentials(dir, "cell:cell-pass")};
}

std::string file_text(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// The births of node, in order.
std::vector<Seen> births(const std::vector<Seen>& seen, const std::string& node) {
  return of_type(seen, MessageType::kNBirth, node);
}

// The value of a node metric by name, in the newest NDATA or NBIRTH of node that carries it.
std::optional<sp::MetricValue> latest(const std::vector<Seen>& seen, const std::string& node, const std::string& name) {
  std::optional<std::uint64_t> alias;
  std::optional<sp::MetricValue> value;
  for (const auto& s : seen) {
    if (!s.topic || s.topic->node != node || !s.payload) continue;
    if (s.topic->type == MessageType::kNBirth) {
      const auto a = aliases(*s.payload);
      if (const auto it = a.find(name); it != a.end()) alias = it->second;
      value = metric_value(*s.payload, name);
    } else if (s.topic->type == MessageType::kNData && alias) {
      if (auto v = metric_value(*s.payload, "", alias)) value = v;
    }
  }
  return value;
}

template <class T>
std::optional<T> latest_as(const std::vector<Seen>& seen, const std::string& node, const std::string& name) {
  const auto v = latest(seen, node, name);
  if (!v || !std::holds_alternative<T>(*v)) return std::nullopt;
  return std::get<T>(*v);
}

std::int64_t start_job(std::uint16_t status_port, const std::string& token, int count, int seed) {
  LineClient c;
  if (!c.connect(status_port)) return 0;
  const auto r = daemon::test::request_when_ready(
      c, {{"cmd", "job.start"}, {"token", token}, {"count", count}, {"seed", seed}}, 30s);
  if (!r || !r->value("ok", false)) return 0;
  return (*r)["result"]["job"].get<std::int64_t>();
}

// An NCMD to node (or a DCMD to one of its devices), as the plant's host application would send it.
Message ncmd(const std::string& node, std::vector<sp::Metric> metrics, bool retain = false,
             const std::string& device = {}) {
  sp::Payload p;
  p.timestamp = sp::now_ms();
  p.metrics = std::move(metrics);
  const MessageType type = device.empty() ? MessageType::kNCmd : MessageType::kDCmd;
  return Message{sp::make_topic(type, kGroup, node, device), sp::encode(p), 1, retain};
}

sp::Metric named(std::string name, sp::MetricValue v) {
  sp::Metric m;
  m.name = std::move(name);
  m.value = std::move(v);
  return m;
}

std::vector<sp::Metric> job_command(const std::string& id, const std::string& token, const std::string& job) {
  return {named("Command/Job Start", job), named("Command/Id", id), named("Command/Token", token)};
}

// NDATA results for command id, in order: (ok, result text, reply JSON).
struct Result {
  bool ok = false;
  std::string result;
  std::string reply;
};
// A result is in an NDATA (by alias), or in an NBIRTH (by name) when it came while the node was unborn
// (a retained command is delivered on subscribing, before the birth).
std::vector<Result> results_for(const std::vector<Seen>& seen, const std::string& node, const std::string& id) {
  std::map<std::string, std::uint64_t> a;
  std::vector<Result> out;
  for (const auto& s : seen) {
    if (!s.topic || s.topic->node != node || !s.payload) continue;
    const bool birth = s.topic->type == MessageType::kNBirth;
    if (birth) a = aliases(*s.payload);
    if ((!birth && s.topic->type != MessageType::kNData) || a.empty()) continue;
    const auto value = [&](const std::string& name) {
      return birth ? metric_value(*s.payload, name) : metric_value(*s.payload, "", a[name]);
    };
    const auto got = value("Command/Last Id");
    if (!got || !std::holds_alternative<std::string>(*got) || std::get<std::string>(*got) != id) continue;
    Result r;
    if (auto v = value("Command/Last Ok"); v && std::holds_alternative<bool>(*v)) r.ok = std::get<bool>(*v);
    if (auto v = value("Command/Last Result"); v && std::holds_alternative<std::string>(*v)) r.result = std::get<std::string>(*v);
    if (auto v = value("Command/Last Reply"); v && std::holds_alternative<std::string>(*v)) r.reply = std::get<std::string>(*v);
    if (birth && r.result.empty()) continue;  // an empty birth value, not a result
    out.push_back(r);
  }
  return out;
}

std::string hex(const std::string& bytes) {
  static constexpr char kDigits[] = "0123456789abcdef";
  std::string s;
  for (const char c : bytes) {
    s += kDigits[static_cast<unsigned char>(c) >> 4];
    s += kDigits[static_cast<unsigned char>(c) & 0xF];
  }
  return s;
}

// The messages decoded by Python's protobuf (decode_sparkplug.py), one JSON object each.
std::vector<nlohmann::json> python_decode(const std::vector<Seen>& seen, const std::string& file) {
  {
    std::ofstream out(file);
    for (const auto& s : seen) out << s.message.topic << '\t' << hex(s.message.payload) << '\n';
  }
  const std::string cmd = std::string("'") + HBEAM_PYTHON + "' '" + HBEAM_PY_DECODER + "' '" + HBEAM_PY_PATH + "' '" + file + "'";
  std::vector<nlohmann::json> out;
  std::FILE* p = ::popen(cmd.c_str(), "r");
  if (p == nullptr) return out;
  std::string line;
  char buf[4096];
  while (std::fgets(buf, sizeof buf, p) != nullptr) {
    line += buf;
    if (!line.empty() && line.back() == '\n') {
      out.push_back(nlohmann::json::parse(line, nullptr, false));
      line.clear();
    }
  }
  EXPECT_EQ(::pclose(p), 0) << cmd;
  return out;
}

class SparkplugCell : public ::testing::Test {
 protected:
  void SetUp() override {
    const std::string name = ::testing::UnitTest::GetInstance()->current_test_info()->name();
    dir_ = std::make_unique<BuildTreeDir>("sp-" + name);
    broker_ = std::make_unique<MosquittoBroker>(dir_->path() / "broker");
    ASSERT_TRUE(broker_->start()) << broker_->log();
    fleet_ = std::make_unique<Recorder>(*broker_, "fleet", "fleet-pass", std::vector<std::string>{"spBv1.0/plant/#"});
    ASSERT_TRUE(fleet_->wait_connected(10s));
  }
  void TearDown() override {
    if (HasFailure() && broker_) std::cerr << "broker log:\n" << broker_->log() << "\n";
  }

  bool wait_births(const std::string& node, std::size_t n, std::chrono::seconds deadline = 20s) {
    return fleet_->wait([&](const auto& seen) { return births(seen, node).size() >= n; }, deadline);
  }
  bool wait_devices(const std::string& node, std::size_t n, std::chrono::seconds deadline = 20s) {
    return fleet_->wait([&](const auto& seen) { return of_type(seen, MessageType::kDBirth, node).size() >= n; }, deadline);
  }

  std::unique_ptr<BuildTreeDir> dir_;
  std::unique_ptr<MosquittoBroker> broker_;
  std::unique_ptr<Recorder> fleet_;
};

TEST_F(SparkplugCell, BirthDataDeathSequenceIsDecodedAlikeByPythonAndMatchesTheRecord) {
  TempDir tmp;
  const DaemonConfig cfg = cell_config(tmp, *broker_, "cell-1");
  std::int64_t job = 0;
  {
    RunningDaemon d(cfg);
    ASSERT_TRUE(wait_births("cell-1", 1));
    ASSERT_TRUE(wait_devices("cell-1", 5));
    job = start_job(d->status_port(), d->token(), 2, 3);
    ASSERT_GT(job, 0);
    ASSERT_TRUE(fleet_->wait(
        [&](const auto& seen) { return latest_as<std::int64_t>(seen, "cell-1", "Last Job/Id") == job; }, 90s));
    EXPECT_EQ(d.stop(), 0);
  }
  ASSERT_TRUE(fleet_->wait([](const auto& seen) { return !of_type(seen, MessageType::kNDeath, "cell-1").empty(); }, 10s));
  std::vector<Seen> seen;
  for (const auto& s : fleet_->seen())
    if (s.topic && s.topic->node == "cell-1") seen.push_back(s);

  // bdSeq 0 in the birth and the death; seq 0 at NBIRTH, then +1 on every message but NDEATH.
  const auto nb = births(seen, "cell-1");
  ASSERT_EQ(nb.size(), 1U);
  EXPECT_EQ(bd_seq(nb[0]), 0);
  const auto nd = of_type(seen, MessageType::kNDeath, "cell-1");
  ASSERT_EQ(nd.size(), 1U);
  EXPECT_EQ(bd_seq(nd[0]), 0);
  ASSERT_EQ(seen.front().topic->type, MessageType::kNBirth);
  EXPECT_EQ(seen.back().topic->type, MessageType::kNDeath);
  std::uint64_t expect = 0;
  for (const auto& s : seen) {
    ASSERT_TRUE(s.payload) << s.message.topic;
    if (s.topic->type == MessageType::kNDeath) {
      EXPECT_FALSE(s.payload->seq);
      continue;
    }
    EXPECT_EQ(s.payload->seq, expect) << s.message.topic;
    expect = (expect + 1) % 256;
  }

  // The record's job is the one the broker saw finish.
  const auto rows = daemon::test::query(cfg.db, "SELECT status, makespan_steps FROM jobs WHERE id = " + std::to_string(job));
  ASSERT_EQ(rows.size(), 1U);
  EXPECT_EQ(rows[0][0], "done");
  EXPECT_EQ(latest_as<std::string>(seen, "cell-1", "Last Job/Outcome"), "done");
  EXPECT_EQ(latest_as<std::int64_t>(seen, "cell-1", "Last Job/Makespan Steps"), std::stoll(rows[0][1]));

  // Python's protobuf reads the same messages: topics, seqs, names only at birth, the same values.
  const auto py = python_decode(seen, dir_->file("sequence.txt"));
  ASSERT_EQ(py.size(), seen.size());
  const auto birth_aliases = aliases(*nb[0].payload);
  bool saw_job_in_python = false;
  for (std::size_t i = 0; i < seen.size(); ++i) {
    const nlohmann::json& p = py[i];
    ASSERT_TRUE(p.is_object()) << i;
    EXPECT_EQ(p["topic"], seen[i].message.topic);
    if (seen[i].payload->seq)
      EXPECT_EQ(p["seq"], *seen[i].payload->seq);
    else
      EXPECT_TRUE(p["seq"].is_null());
    ASSERT_EQ(p["metrics"].size(), seen[i].payload->metrics.size());
    const auto type = seen[i].topic->type;
    for (const auto& m : p["metrics"]) {
      if (type == MessageType::kNData || type == MessageType::kDData) {
        EXPECT_FALSE(m.contains("name")) << m;  // aliases only after birth
        EXPECT_FALSE(m.contains("datatype")) << m;
        EXPECT_TRUE(m.contains("alias")) << m;
        if (m["alias"] == birth_aliases.at("Last Job/Id") && m["value"] == job) saw_job_in_python = true;
      } else if (type == MessageType::kNBirth || type == MessageType::kDBirth) {
        EXPECT_TRUE(m.contains("name")) << m;
        EXPECT_TRUE(m.contains("datatype")) << m;
      }
    }
  }
  EXPECT_TRUE(saw_job_in_python);
  EXPECT_EQ(py.front()["metrics"][0]["name"], "bdSeq");
  EXPECT_EQ(py.back()["metrics"][0]["value"], 0);
}

TEST_F(SparkplugCell, ARebirthRequestRepublishesTheBirthsWithTheSameBdSeq) {
  TempDir tmp;
  RunningDaemon d(cell_config(tmp, *broker_, "cell-r"));
  ASSERT_TRUE(wait_births("cell-r", 1));
  ASSERT_TRUE(wait_devices("cell-r", 5));
  fleet_->publish(ncmd("cell-r", {named("Node Control/Rebirth", true)}));
  ASSERT_TRUE(wait_births("cell-r", 2, 10s));
  ASSERT_TRUE(wait_devices("cell-r", 10, 10s));
  const auto nb = births(fleet_->seen(), "cell-r");
  EXPECT_EQ(bd_seq(nb[1]), bd_seq(nb[0]));
  EXPECT_EQ(nb[1].payload->seq, 0U);
  EXPECT_EQ(d->mqtt_metrics()["births"], 2);
}

TEST_F(SparkplugCell, ABrokerKilledMidJobCostsNothingAndTheCellRebirthsWithTheNextBdSeq) {
  TempDir tmp;
  const DaemonConfig cfg = cell_config(tmp, *broker_, "cell-k");
  RunningDaemon d(cfg);
  ASSERT_TRUE(wait_births("cell-k", 1));
  const std::int64_t job = start_job(d->status_port(), d->token(), 6, 11);
  ASSERT_GT(job, 0);
  broker_->kill();
  std::this_thread::sleep_for(500ms);
  ASSERT_TRUE(broker_->start()) << broker_->log();
  // The cell births again on its own; the fleet may come back after that birth, and then asks for one,
  // as a Sparkplug host does when it reconnects (a rebirth keeps the session's bdSeq).
  ASSERT_TRUE(fleet_->wait_connected(15s, 2));
  if (!wait_births("cell-k", 2, 2s)) fleet_->publish(ncmd("cell-k", {named("Node Control/Rebirth", true)}));
  ASSERT_TRUE(wait_births("cell-k", 2, 15s));
  const auto nb = births(fleet_->seen(), "cell-k");
  // bdSeq goes up with every CONNECT (the attempts while the broker was down too); the birth and the
  // will of the new session carry the same one.
  EXPECT_GT(bd_seq(nb[1]), bd_seq(nb[0]));
  EXPECT_EQ(nb[1].payload->seq, 0U);
  ASSERT_TRUE(fleet_->wait(
      [&](const auto& seen) { return latest_as<std::int64_t>(seen, "cell-k", "Last Job/Id") == job; }, 90s));
  const auto rows = daemon::test::query(cfg.db, "SELECT status FROM jobs");
  ASSERT_EQ(rows.size(), 1U);
  EXPECT_EQ(rows[0][0], "done");
  EXPECT_EQ(daemon::test::query(cfg.db, "SELECT idx FROM plates WHERE status = 'done'").size(), 6U);
  const auto m = d->mqtt_metrics();
  EXPECT_GE(m["disconnects"].get<int>(), 1);
  EXPECT_GE(m["connects"].get<int>(), 2);
  EXPECT_EQ(m["bd_seq"], bd_seq(nb[1]));
}

TEST_F(SparkplugCell, ABrokerDownOrRefusingChangesNoJob) {
  for (const bool refusing : {false, true}) {
    SCOPED_TRACE(refusing ? "refusing broker" : "no broker");
    TempDir tmp;
    DaemonConfig cfg = cell_config(tmp, *broker_, "cell-x");
    if (refusing) {
      cfg.mqtt.credentials_file = write_credentials(tmp, "cell:wrong-pass");
    } else {
      cfg.mqtt.broker = "127.0.0.1:" + std::to_string(free_port());
    }
    RunningDaemon d(cfg);
    const std::int64_t job = start_job(d->status_port(), d->token(), 2, 4);
    ASSERT_GT(job, 0);
    LineClient c;
    ASSERT_TRUE(c.connect(d->status_port()));
    const auto st = daemon::test::wait_status(
        c, [&](const nlohmann::json& s) { return s["last_job"].is_object() && s["last_job"]["id"] == job; }, 90s);
    ASSERT_TRUE(st);
    EXPECT_EQ((*st)["last_job"]["status"], "done");
    const auto m = d->mqtt_metrics();
    EXPECT_FALSE(m["connected"].get<bool>());
    EXPECT_EQ(m["connects"], 0);
    EXPECT_GE(m["connect_failures"].get<int>(), 1);
    EXPECT_EQ(m["published"], 0);
  }
  EXPECT_TRUE(births(fleet_->seen(), "cell-x").empty());
}

TEST_F(SparkplugCell, ASigkilledHbeamdsWillIsItsNdeathWithTheBirthsBdSeq) {
  TempDir tmp;
  daemon::test::HbeamdProcess p(hbeamd_args(tmp, *broker_, "cell-9", tmp.file("record.db")), tmp.file("hbeamd.log"));
  ASSERT_TRUE(wait_births("cell-9", 1)) << p.log();
  p.signal(SIGKILL);
  EXPECT_TRUE(p.wait_exit(5s));
  ASSERT_TRUE(fleet_->wait([](const auto& seen) { return !of_type(seen, MessageType::kNDeath, "cell-9").empty(); }, 10s))
      << broker_->log();
  const auto seen = fleet_->seen();
  EXPECT_EQ(bd_seq(of_type(seen, MessageType::kNDeath, "cell-9")[0]), bd_seq(births(seen, "cell-9")[0]));
}

TEST_F(SparkplugCell, ARestartedHbeamdContinuesItsBdSeqSoThatALateDeathOfTheLastRunKillsNothing) {
  TempDir tmp;
  const std::string db = tmp.file("record.db");
  const auto args = hbeamd_args(tmp, *broker_, "cell-s", db);
  auto death_with = [&](std::int64_t bd) {
    return fleet_->wait(
        [&](const auto& seen) {
          for (const auto& s : of_type(seen, MessageType::kNDeath, "cell-s"))
            if (bd_seq(s) == bd) return true;
          return false;
        },
        10s);
  };
  {
    daemon::test::HbeamdProcess p(args, tmp.file("hbeamd-1.log"));
    ASSERT_TRUE(wait_births("cell-s", 1)) << p.log();
    p.signal(SIGTERM);  // a clean stop: its NDEATH published before the disconnect
    EXPECT_EQ(p.wait_exit(20s), 0) << p.log();
    EXPECT_NE(p.log().find("bdSeq starts at 0"), std::string::npos) << p.log();
  }
  ASSERT_TRUE(death_with(0)) << broker_->log();  // a new record: the first session's bdSeq is 0
  {
    // The same record: the new process's first session takes the last one's bdSeq + 1, and so does
    // the will it registers (delivered by the broker when this one is SIGKILLed).
    daemon::test::HbeamdProcess p(args, tmp.file("hbeamd-2.log"));
    ASSERT_TRUE(wait_births("cell-s", 2)) << p.log();
    EXPECT_NE(p.log().find("last bdSeq 0"), std::string::npos) << p.log();
    p.signal(SIGKILL);
    EXPECT_TRUE(p.wait_exit(5s));
  }
  ASSERT_TRUE(death_with(1)) << broker_->log();
  const auto seen = fleet_->seen();
  const auto nb = births(seen, "cell-s");
  ASSERT_EQ(nb.size(), 2U);
  EXPECT_EQ(bd_seq(nb[0]), 0);
  EXPECT_EQ(bd_seq(nb[1]), 1);
  EXPECT_EQ(file_text(daemon::bd_seq_file_for(db)), "1\n");
  // Every death is one of the two sessions' (the first run's clean NDEATH, and under load maybe the
  // broker's copy of its will too, if the disconnect did not finish in time: the same bdSeq).
  std::vector<Seen> old_deaths;
  std::optional<Seen> new_death;
  for (const auto& d : of_type(seen, MessageType::kNDeath, "cell-s")) {
    ASSERT_TRUE(bd_seq(d) == 0 || bd_seq(d) == 1) << bd_seq(d);
    if (bd_seq(d) == 0) old_deaths.push_back(d);
    if (bd_seq(d) == 1) new_death = d;
  }
  ASSERT_TRUE(new_death);

  // A host that gets the first run's NDEATH only after the second run's NBIRTH (they are different
  // topics: MQTT does not order them) keeps the new session alive; the second run's NDEATH ends it.
  sp::HostView host(kGroup);
  (void)host.on_message(nb[0].message.topic, nb[0].message.payload, 1);
  (void)host.on_message(nb[1].message.topic, nb[1].message.payload, 2);
  for (const auto& d : old_deaths) (void)host.on_message(d.message.topic, d.message.payload, 3);
  EXPECT_TRUE(host.nodes().at("cell-s").online);
  EXPECT_EQ(host.nodes().at("cell-s").bd_seq, 1);
  (void)host.on_message(new_death->message.topic, new_death->message.payload, 4);
  EXPECT_FALSE(host.nodes().at("cell-s").online);
  EXPECT_EQ(host.nodes().at("cell-s").died_ms, 4U);
}

TEST_F(SparkplugCell, ACorruptOrUnwritableBdSeqFileIsLoggedAndTheCellRunsFromBdSeqZero) {
  for (const bool unwritable : {false, true}) {
    SCOPED_TRACE(unwritable ? "a directory where the file goes" : "a corrupt file");
    TempDir tmp;
    const std::string db = tmp.file("record.db");
    const std::string file = daemon::bd_seq_file_for(db);
    const std::string node = unwritable ? "cell-u" : "cell-z";
    if (unwritable) {
      std::filesystem::create_directory(file);
    } else {
      std::ofstream(file) << "seventeen\n";
    }
    daemon::test::HbeamdProcess p(hbeamd_args(tmp, *broker_, node, db), tmp.file("hbeamd.log"));
    ASSERT_TRUE(wait_births(node, 1)) << p.log();
    EXPECT_EQ(bd_seq(births(fleet_->seen(), node)[0]), 0);
    const std::string log = p.log();
    EXPECT_NE(log.find(unwritable ? "not a regular file" : "corrupt"), std::string::npos) << log;
    EXPECT_NE(log.find("starting at bdSeq 0"), std::string::npos) << log;
    if (unwritable) {
      EXPECT_NE(log.find("cannot rename"), std::string::npos) << log;
    }
    // The daemon runs: its status port answers and a job from it is done.
    const auto port = p.status_port(10s);
    ASSERT_TRUE(port) << log;
    const std::int64_t job = start_job(*port, daemon::read_secret_file(tmp.file("token"), "token"), 1, 5);
    LineClient c;
    ASSERT_TRUE(c.connect(*port));
    const auto metrics = daemon::test::request_when_ready(c, {{"cmd", "metrics"}}, 10s);
    ASSERT_TRUE(metrics);
    const nlohmann::json& m = (*metrics)["result"]["mqtt"];
    EXPECT_EQ(m["bd_seq"], 0);
    if (unwritable) {
      EXPECT_GE(m["bd_seq_save_failures"].get<int>(), 1) << m;
    } else {
      EXPECT_EQ(m["bd_seq_save_failures"], 0) << m;
      EXPECT_EQ(file_text(file), "0\n");  // the corrupt value replaced by this session's
    }
    if (job > 0) {
      EXPECT_TRUE(daemon::test::wait_status(
          c, [&](const nlohmann::json& s) { return s["last_job"].is_object() && s["last_job"]["id"] == job; }, 90s));
    } else {
      ADD_FAILURE() << "no job started\n" << p.log();
    }
    p.signal(SIGTERM);
    EXPECT_EQ(p.wait_exit(20s), 0) << p.log();
  }
}

TEST_F(SparkplugCell, ACommandStartsAJobOnceWhateverItsCopies) {
  TempDir tmp;
  const DaemonConfig cfg = cell_config(tmp, *broker_, "cell-c");
  std::string token;
  {
    RunningDaemon d(cfg);
    token = d->token();
    ASSERT_TRUE(wait_births("cell-c", 1));
    ASSERT_TRUE(wait_devices("cell-c", 5));
    // Refused before the cell: no id, a wrong token (the control protocol's own check).
    fleet_->publish(ncmd("cell-c", {named("Command/Job Start", std::string(R"({"count": 2})")),
                                    named("Command/Token", token)}));
    fleet_->publish(ncmd("cell-c", job_command("bad-token", "nope", R"({"count": 2, "seed": 1})")));
    ASSERT_TRUE(fleet_->wait([](const auto& seen) { return !results_for(seen, "cell-c", "bad-token").empty(); }, 10s));
    const auto bad = results_for(fleet_->seen(), "cell-c", "bad-token");
    EXPECT_FALSE(bad[0].ok);
    EXPECT_NE(bad[0].result.find("token"), std::string::npos) << bad[0].result;
    const auto no_id = results_for(fleet_->seen(), "cell-c", "");
    ASSERT_FALSE(no_id.empty());
    EXPECT_NE(no_id[0].result.find("Command/Id"), std::string::npos) << no_id[0].result;

    // The command, then the same command again (a duplicate delivery): one job, two equal answers.
    fleet_->publish(ncmd("cell-c", job_command("job-1", token, R"({"count": 2, "seed": 7})")));
    ASSERT_TRUE(fleet_->wait([](const auto& seen) { return !results_for(seen, "cell-c", "job-1").empty(); }, 30s));
    fleet_->publish(ncmd("cell-c", job_command("job-1", token, R"({"count": 2, "seed": 7})")));
    ASSERT_TRUE(fleet_->wait([](const auto& seen) { return results_for(seen, "cell-c", "job-1").size() >= 2; }, 10s));
    const auto r = results_for(fleet_->seen(), "cell-c", "job-1");
    EXPECT_TRUE(r[0].ok) << r[0].result;
    EXPECT_EQ(r[1].reply, r[0].reply);
    const auto reply = nlohmann::json::parse(r[0].reply);
    const std::int64_t job = reply["job"].get<std::int64_t>();
    ASSERT_TRUE(fleet_->wait(
        [&](const auto& seen) { return latest_as<std::int64_t>(seen, "cell-c", "Last Job/Id") == job; }, 90s));

    // A retained command runs once when it is published live...
    fleet_->publish(ncmd("cell-c", job_command("job-2", token, R"({"count": 1, "seed": 2})"), true));
    ASSERT_TRUE(fleet_->wait([](const auto& seen) { return !results_for(seen, "cell-c", "job-2").empty(); }, 30s));
    EXPECT_TRUE(results_for(fleet_->seen(), "cell-c", "job-2")[0].ok);
    EXPECT_EQ(d->mqtt_metrics()["commands_duplicate"], 1);
  }
  // ...and the broker's retained copy, delivered to the restarted daemon, is refused.
  {
    RunningDaemon d(cfg);
    ASSERT_TRUE(wait_births("cell-c", 2));
    ASSERT_TRUE(fleet_->wait([](const auto& seen) { return results_for(seen, "cell-c", "job-2").size() >= 2; }, 20s));
    const auto r = results_for(fleet_->seen(), "cell-c", "job-2");
    EXPECT_FALSE(r.back().ok);
    EXPECT_NE(r.back().result.find("retained"), std::string::npos) << r.back().result;
  }
  EXPECT_EQ(daemon::test::query(cfg.db, "SELECT id FROM jobs").size(), 2U);  // job-1 and job-2, once each
}

TEST_F(SparkplugCell, PauseResumeEstopAndResetFromThePlantGoThroughTheControlProtocol) {
  TempDir tmp;
  const DaemonConfig cfg = cell_config(tmp, *broker_, "cell-p", 5.0);
  RunningDaemon d(cfg);
  const std::string token = d->token();
  ASSERT_TRUE(wait_births("cell-p", 1));
  ASSERT_TRUE(wait_devices("cell-p", 5));
  auto answered = [&](const std::string& id) {
    EXPECT_TRUE(fleet_->wait([&](const auto& seen) { return !results_for(seen, "cell-p", id).empty(); }, 30s)) << id;
    const auto r = results_for(fleet_->seen(), "cell-p", id);
    return r.empty() ? Result{} : r.front();
  };
  auto state_is = [&](const std::string& state) {
    return fleet_->wait([&](const auto& seen) { return latest_as<std::string>(seen, "cell-p", "Cell/State") == state; }, 30s);
  };
  // A job given as plates, as the status port takes them.
  fleet_->publish(ncmd("cell-p", job_command("p-start", token, R"({"plates": [{"side": 0, "y": 2.5}, {"side": 1, "y": 5.0}]})")));
  EXPECT_TRUE(answered("p-start").ok);
  ASSERT_TRUE(state_is("running"));
  fleet_->publish(ncmd("cell-p", {named("Command/Pause", true), named("Command/Id", std::string("p-pause")),
                                  named("Command/Token", token)}));
  EXPECT_TRUE(answered("p-pause").ok);
  ASSERT_TRUE(state_is("paused"));
  // A resume is refused while the stations are still going SAFE (the cell's own check): sent again,
  // under a new id each time, as an operator would.
  bool resumed = false;
  for (int i = 0; i < 50 && !resumed; ++i) {
    const std::string id = "p-resume-" + std::to_string(i);
    fleet_->publish(ncmd("cell-p", {named("Command/Resume", true), named("Command/Id", id), named("Command/Token", token)}));
    const Result r = answered(id);
    resumed = r.ok;
    if (!r.ok) {
      ASSERT_NE(r.result.find("cannot resume"), std::string::npos) << r.result;
      std::this_thread::sleep_for(50ms);
    }
  }
  EXPECT_TRUE(resumed);
  ASSERT_TRUE(state_is("running"));
  // An estop needs neither id nor token, like the stop button of the status port.
  fleet_->publish(ncmd("cell-p", {named("Command/Estop", std::string("smoke at the line"))}));
  ASSERT_TRUE(state_is("fault"));
  EXPECT_NE(latest_as<std::string>(fleet_->seen(), "cell-p", "Cell/Fault").value_or("").find("smoke at the line"),
            std::string::npos);
  // A reset without the token is the control protocol's refusal; with it, the fault clears.
  fleet_->publish(ncmd("cell-p", {named("Command/Reset", true), named("Command/Id", std::string("p-reset-0"))}));
  const Result no_token = answered("p-reset-0");
  EXPECT_FALSE(no_token.ok);
  EXPECT_NE(no_token.result.find("token"), std::string::npos) << no_token.result;
  fleet_->publish(ncmd("cell-p", {named("Command/Reset", true), named("Command/Id", std::string("p-reset")),
                                  named("Command/Token", token)}));
  EXPECT_TRUE(answered("p-reset").ok);
  EXPECT_TRUE(state_is("paused"));  // the job waits for a resume after a reset, as on the status port
  const auto faults = daemon::test::query(cfg.db, "SELECT code, message FROM faults");
  ASSERT_EQ(faults.size(), 1U);
  EXPECT_NE(faults[0][1].find("smoke at the line"), std::string::npos);
}

TEST_F(SparkplugCell, ACommandWhileTheStationsAreDownIsRefusedNotQueued) {
  TempDir tmp;
  DaemonConfig cfg = cell_config(tmp, *broker_, "cell-d");
  cfg.emulate = false;
  for (auto& s : cfg.stations) s.port = free_port();  // nobody there
  RunningDaemon d(cfg);
  ASSERT_TRUE(wait_births("cell-d", 1));
  fleet_->publish(ncmd("cell-d", job_command("down-1", d->token(), R"({"count": 2, "seed": 1})")));
  ASSERT_TRUE(fleet_->wait([](const auto& seen) { return !results_for(seen, "cell-d", "down-1").empty(); }, 10s));
  const auto r = results_for(fleet_->seen(), "cell-d", "down-1");
  EXPECT_FALSE(r[0].ok);
  EXPECT_NE(r[0].result.find("cannot start"), std::string::npos) << r[0].result;
  EXPECT_TRUE(daemon::test::query(cfg.db, "SELECT id FROM jobs").empty());
  EXPECT_TRUE(of_type(fleet_->seen(), MessageType::kDBirth, "cell-d").empty());  // no robot online
}

TEST_F(SparkplugCell, AClientOutsideTheAclCanNeitherCommandNorReadWhatItHides) {
  TempDir tmp;
  const DaemonConfig cfg = cell_config(tmp, *broker_, "cell-a");
  RunningDaemon d(cfg);
  Recorder viewer(*broker_, "viewer", "viewer-pass", {"spBv1.0/#"}, "viewer");
  ASSERT_TRUE(viewer.wait_connected(10s));
  ASSERT_TRUE(wait_births("cell-a", 1));
  ASSERT_TRUE(wait_devices("cell-a", 5));
  viewer.publish(ncmd("cell-a", job_command("sneak", d->token(), R"({"count": 1, "seed": 1})")));
  // Rebirth from the fleet: a marker after which anything the viewer's NCMD did would have shown.
  fleet_->publish(ncmd("cell-a", {named("Node Control/Rebirth", true)}));
  ASSERT_TRUE(wait_births("cell-a", 2, 10s));
  ASSERT_TRUE(viewer.wait([](const auto& seen) { return births(seen, "cell-a").size() >= 2; }, 10s));
  EXPECT_EQ(d->mqtt_metrics()["commands"], 1);  // the rebirth only
  EXPECT_TRUE(results_for(fleet_->seen(), "cell-a", "sneak").empty());
  EXPECT_TRUE(daemon::test::query(cfg.db, "SELECT id FROM jobs").empty());
  // The viewer reads births and nothing else.
  for (const auto& s : viewer.seen()) EXPECT_EQ(s.topic->type, MessageType::kNBirth) << s.message.topic;
  // Without credentials nobody gets in at all.
  ClientOptions anon;
  anon.port = broker_->port();
  anon.client_id = "anonymous";
  Client c(anon, {});
  c.start();
  const auto end = std::chrono::steady_clock::now() + 5s;
  while (c.counters().connect_failures == 0 && std::chrono::steady_clock::now() < end) std::this_thread::sleep_for(10ms);
  EXPECT_GE(c.counters().connect_failures, 1U);
  EXPECT_EQ(c.counters().connects, 0U);
  c.stop();
}

TEST_F(SparkplugCell, ADcmdWritingARobotIsRefusedNeverActedOnAndADeviceRebirthRepublishesItsBirth) {
  TempDir tmp;
  daemon::test::HbeamdProcess p(hbeamd_args(tmp, *broker_, "cell-m", tmp.file("record.db")), tmp.file("hbeamd.log"));
  ASSERT_TRUE(wait_births("cell-m", 1)) << p.log();
  ASSERT_TRUE(wait_devices("cell-m", 5)) << p.log();
  const auto port = p.status_port(10s);
  ASSERT_TRUE(port);
  LineClient c;
  ASSERT_TRUE(c.connect(*port));
  const auto before = daemon::test::request_when_ready(c, {{"cmd", "status"}}, 10s);
  ASSERT_TRUE(before);
  std::map<std::string, std::uint64_t> w1;
  for (const auto& s : of_type(fleet_->seen(), MessageType::kDBirth, "cell-m"))
    if (s.topic->device == "W1") w1 = aliases(*s.payload);
  ASSERT_EQ(w1.count("Target Y"), 1U);

  // A write to W1's metrics, by name with a command id and by alias without one: refused, answered.
  fleet_->publish(ncmd("cell-m", {named("Y", 5.0), named("Command/Id", std::string("dcmd-1"))}, false, "W1"));
  sp::Metric target;
  target.alias = w1.at("Target Y");
  target.value = 9.0;
  fleet_->publish(ncmd("cell-m", {target}, false, "W1"));
  ASSERT_TRUE(fleet_->wait([](const auto& seen) { return !results_for(seen, "cell-m", "dcmd-1").empty(); }, 10s));
  const Result by_name = results_for(fleet_->seen(), "cell-m", "dcmd-1")[0];
  EXPECT_FALSE(by_name.ok);
  for (const char* part : {"device W1 is read-only", "(DCMD writing 'Y')", "scheduler", "NCMD"})
    EXPECT_NE(by_name.result.find(part), std::string::npos) << part << " in " << by_name.result;
  ASSERT_TRUE(fleet_->wait([](const auto& seen) { return !results_for(seen, "cell-m", "").empty(); }, 10s));
  const Result by_alias = results_for(fleet_->seen(), "cell-m", "")[0];
  EXPECT_FALSE(by_alias.ok);
  EXPECT_NE(by_alias.result.find("'Target Y'"), std::string::npos) << by_alias.result;

  // Device Control/Rebirth: W2's DBIRTH again, in the same session (no NBIRTH, seq going on).
  fleet_->publish(ncmd("cell-m", {named(std::string(sp::kDeviceRebirthMetric), true)}, false, "W2"));
  auto w2_births = [](const std::vector<Seen>& seen) {
    std::size_t n = 0;
    for (const auto& s : of_type(seen, MessageType::kDBirth, "cell-m")) n += s.topic->device == "W2" ? 1U : 0U;
    return n;
  };
  ASSERT_TRUE(fleet_->wait([&](const auto& seen) { return w2_births(seen) >= 2; }, 10s)) << p.log();
  const auto seen = fleet_->seen();
  EXPECT_EQ(births(seen, "cell-m").size(), 1U);
  sp::HostView host(kGroup);
  for (const auto& s : seen)
    if (s.topic && s.topic->node == "cell-m") {
      EXPECT_FALSE(host.on_message(s.message.topic, s.message.payload, 1).rebirth);
    }
  EXPECT_EQ(host.nodes().at("cell-m").seq_gaps, 0U);
  EXPECT_TRUE(host.nodes().at("cell-m").devices.at("W2").online);

  // Nothing moved and nothing started; the refusals are counted and logged with their origin.
  const auto after = daemon::test::request_when_ready(c, {{"cmd", "status"}}, 10s);
  ASSERT_TRUE(after);
  EXPECT_EQ((*after)["result"]["state"], "idle");
  for (std::size_t i = 0; i < sp::kRobotDevices.size(); ++i)
    EXPECT_EQ((*after)["result"]["robots"][i]["target_y"], (*before)["result"]["robots"][i]["target_y"]) << i;
  EXPECT_TRUE(daemon::test::query(tmp.file("record.db"), "SELECT id FROM jobs").empty());
  const auto metrics = daemon::test::request_when_ready(c, {{"cmd", "metrics"}}, 10s);
  ASSERT_TRUE(metrics);
  const nlohmann::json& m = (*metrics)["result"]["mqtt"];
  EXPECT_EQ(m["device_commands_refused"], 2) << m;
  EXPECT_EQ(m["commands_refused"], 2) << m;
  EXPECT_EQ(m["device_rebirths"], 1) << m;
  EXPECT_EQ(m["commands"], 3) << m;
  const std::string log = p.log();
  EXPECT_NE(log.find("DCMD W1 from mqtt plant/cell-m (command dcmd-1): refused"), std::string::npos) << log;
  EXPECT_NE(log.find("DCMD W1 from mqtt plant/cell-m (command without id): refused"), std::string::npos) << log;
  EXPECT_NE(log.find("rebirth of device W2 requested"), std::string::npos) << log;
}

TEST(SparkplugTls, OverTlsTheCellVerifiesTheBrokerAndRefusesAnotherOne) {
  BuildTreeDir dir("sp-tls");
  MosquittoBroker broker(dir.path() / "broker");
  ASSERT_TRUE(broker.enable_tls());
  ASSERT_TRUE(broker.start()) << broker.log();
  Recorder fleet(broker, "fleet", "fleet-pass", {"spBv1.0/plant/#"});
  ASSERT_TRUE(fleet.wait_connected(10s));
  TempDir tmp;
  DaemonConfig cfg = cell_config(tmp, broker, "cell-tls");
  cfg.mqtt.broker = "127.0.0.1:" + std::to_string(broker.tls_port());
  cfg.mqtt.tls_ca_file = broker.file("server.pem");
  RunningDaemon d(cfg);
  ASSERT_TRUE(fleet.wait([](const auto& seen) { return !births(seen, "cell-tls").empty(); }, 20s)) << broker.log();
  EXPECT_EQ(d->mqtt_metrics()["connects"], 1);

  // A broker whose certificate the CA did not sign is not talked to.
  TempDir tmp2;
  DaemonConfig other = cell_config(tmp2, broker, "cell-wrong-ca");
  other.mqtt.broker = cfg.mqtt.broker;
  other.mqtt.tls_ca_file = broker.file("other.pem");
  RunningDaemon d2(other);
  const auto end = std::chrono::steady_clock::now() + 10s;
  while (d2->mqtt_metrics()["connect_failures"].get<int>() < 2 && std::chrono::steady_clock::now() < end)
    std::this_thread::sleep_for(20ms);
  EXPECT_GE(d2->mqtt_metrics()["connect_failures"].get<int>(), 2);
  EXPECT_EQ(d2->mqtt_metrics()["connects"], 0);
  EXPECT_TRUE(births(fleet.seen(), "cell-wrong-ca").empty());
}

}  // namespace
}  // namespace hbeam::mqtt::test
