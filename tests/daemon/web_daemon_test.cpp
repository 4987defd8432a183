// The web server wired into a real Daemon, run in-process at a high time scale over loopback:
// /metrics parses and its counters and histograms move while a job runs, /healthz turns 503 with the
// reason when a station goes away, /status carries the job's plates, a /ws client receives the
// telemetry and the events, the page itself is served. And the web flags and keys of the config.

#include "hbeam/daemon/daemon.hpp"  // first: Asio headers

#include <gtest/gtest.h>

#include <memory>
#include <set>
#include <thread>

#include "hbeam/daemon/emulated_stations.hpp"
#include "running_daemon.hpp"
#include "test_support.hpp"
#include "web_test_support.hpp"

namespace hbeam::daemon {
namespace {

using nlohmann::json;
using test::LineClient;
using test::TempDir;
using namespace test::web;

constexpr double kTimeScale = test::test_time_scale(25.0);

DaemonConfig web_config(const TempDir& dir) {
  DaemonConfig c = test::emulated_config(dir, kTimeScale);
  c.backoff_min = std::chrono::milliseconds(50);
  c.backoff_max = std::chrono::milliseconds(200);
  return c;
}

using test::RunningDaemon;

/// Five stations on their own io_context and thread, like separate machines; one can be stopped.
using Stations = EmulatedStations;

/// Polls pred until it holds or the deadline passes (every wait is bounded).
template <class Pred>
bool eventually(Pred pred, std::chrono::seconds deadline) {
  const auto end = Clock::now() + deadline;
  while (Clock::now() < end) {
    if (pred()) return true;
    std::this_thread::sleep_for(20ms);
  }
  return pred();
}

/// Starts a job of count plates over the status port; true when accepted.
bool start_job(std::uint16_t status_port, const std::string& token, int count) {
  LineClient c;
  if (!c.connect(status_port)) return false;
  const auto r = test::request_when_ready(c, {{"cmd", "job.start"}, {"count", count}, {"seed", 7}, {"token", token}}, 20s);
  return r && r->value("ok", false);
}

/// The /metrics text (empty when the request failed or did not answer 200).
std::string metrics_text(std::uint16_t port) {
  const auto r = get(port, "/metrics");
  if (!r || r->status != 200) return {};
  return r->body;
}

double value_or_minus(const std::string& text, const std::string& sample) {
  return sample_value(text, sample).value_or(-1.0);
}

TEST(WebDaemon, MetricsParseAndMoveWhileAJobRuns) {
  TempDir dir;
  RunningDaemon d(web_config(dir));
  const std::uint16_t port = d->web_port();
  ASSERT_NE(port, 0);

  // Before a job: parses, the families are there, nothing done yet.
  std::string text;
  ASSERT_TRUE(eventually([&] { return !(text = metrics_text(port)).empty(); }, 10s));
  std::string bad;
  ASSERT_TRUE(parses_as_prometheus(text, bad)) << "bad line: " << bad;
  EXPECT_EQ(value_or_minus(text, "hbeam_plates_done_total"), 0.0);
  EXPECT_EQ(value_or_minus(text, "hbeam_jobs_done_total"), 0.0);
  EXPECT_GE(value_or_minus(text, "hbeam_control_step_duration_seconds_count"), 0.0);
  EXPECT_EQ(value_or_minus(text, "hbeam_web_clients"), 0.0);
  const auto r = get(port, "/metrics");
  ASSERT_TRUE(r);
  const auto ct = r->headers.find("Content-Type");
  ASSERT_NE(ct, r->headers.end());
  EXPECT_NE(ct->second.find("text/plain; version=0.0.4"), std::string::npos);
  const double steps_before = value_or_minus(text, "hbeam_control_step_duration_seconds_count");

  ASSERT_TRUE(start_job(d->status_port(), d->token(), 3));

  // While it runs: the step histogram counts, a plate is done, the stations' figures move.
  ASSERT_TRUE(eventually(
      [&] {
        text = metrics_text(port);
        return value_or_minus(text, "hbeam_plates_done_total") >= 1.0;
      },
      90s))
      << text;
  ASSERT_TRUE(parses_as_prometheus(text, bad)) << "bad line: " << bad;
  EXPECT_GT(value_or_minus(text, "hbeam_control_step_duration_seconds_count"), steps_before);
  EXPECT_GT(value_or_minus(text, "hbeam_decision_duration_seconds_count"), 0.0);
  EXPECT_GT(value_or_minus(text, "hbeam_control_read_duration_seconds_count"), 0.0);
  EXPECT_GT(value_or_minus(text, "hbeam_control_step_duration_seconds_bucket{le=\"+Inf\"}"), 0.0);
  for (const char* s : {"G", "W1", "W2", "W3", "W4"}) {
    const std::string st = std::string("{station=\"") + s + "\"}";
    EXPECT_GT(value_or_minus(text, "hbeam_station_round_trip_seconds_count" + st), 0.0) << s;
    EXPECT_GT(value_or_minus(text, "hbeam_frames_sent_total" + st), 0.0) << s;
    EXPECT_GT(value_or_minus(text, "hbeam_frames_received_total" + st), 0.0) << s;
    EXPECT_EQ(value_or_minus(text, "hbeam_link_up" + st), 1.0) << s;
    EXPECT_GE(value_or_minus(text, "hbeam_frames_rejected_total{station=\"" + std::string(s) + "\",reason=\"stale\"}"),
              0.0)
        << s;
  }
  EXPECT_EQ(value_or_minus(text, "hbeam_cell_mode{mode=\"running\"}"), 1.0);
  EXPECT_GT(value_or_minus(text, "hbeam_moves_sent_total"), 0.0);

  // /status carries what the page draws: the plates with their status, the beam and dt.
  const auto status = get(port, "/status");
  ASSERT_TRUE(status);
  ASSERT_EQ(status->status, 200u);
  const json s = json::parse(status->body, nullptr, false);
  ASSERT_TRUE(s.is_object());
  EXPECT_DOUBLE_EQ(s.value("beam_length", 0.0), d->config().cell.beam_length);
  EXPECT_DOUBLE_EQ(s.value("dt", 0.0), d->config().cell.dt);
  if (s["job"].is_object()) {  // the job may have ended meanwhile
    ASSERT_TRUE(s["job"]["plates"].is_array());
    EXPECT_EQ(s["job"]["plates"].size(), 3u);
    int done = 0;
    for (const auto& p : s["job"]["plates"]) {
      EXPECT_TRUE(p["y"].is_number());
      EXPECT_TRUE(p["side"] == 0 || p["side"] == 1);
      const std::string st = p.value("status", "");
      EXPECT_TRUE(st == "pending" || st == "in_progress" || st == "done") << st;
      done += st == "done" ? 1 : 0;
    }
    EXPECT_EQ(done, s["job"].value("plates_done", -1));
  }

  // The job ends: the jobs counter moves too.
  ASSERT_TRUE(eventually([&] { return value_or_minus(metrics_text(port), "hbeam_jobs_done_total") >= 1.0; }, 120s));
  text = metrics_text(port);
  EXPECT_EQ(value_or_minus(text, "hbeam_plates_done_total"), 3.0);
  EXPECT_EQ(value_or_minus(text, "hbeam_cell_mode{mode=\"idle\"}"), 1.0);
}

TEST(WebDaemon, HealthzIs200WhenLinksAreUpAnd503WithTheReasonWhenAStationStops) {
  TempDir dir;
  DaemonConfig c = web_config(dir);
  c.emulate = false;
  c.request_timeout = std::chrono::milliseconds(200);
  Stations stations(c);
  for (std::size_t i = 0; i < sim::kAgentCount; ++i) c.stations[i].port = stations.port(i);
  RunningDaemon d(c);
  const std::uint16_t port = d->web_port();

  std::optional<HttpResult> h;
  ASSERT_TRUE(eventually([&] { return (h = get(port, "/healthz")) && h->status == 200; }, 20s))
      << (h ? h->body : "no answer");
  EXPECT_EQ(h->body, "ok\n");

  stations.stop(sim::kW3);
  ASSERT_TRUE(eventually([&] { return (h = get(port, "/healthz")) && h->status == 503; }, 20s))
      << (h ? h->body : "no answer");
  EXPECT_NE(h->body.find("station link down: W3"), std::string::npos) << h->body;
  const std::string text = metrics_text(port);
  EXPECT_EQ(value_or_minus(text, "hbeam_link_up{station=\"W3\"}"), 0.0);
  EXPECT_EQ(value_or_minus(text, "hbeam_link_up{station=\"W2\"}"), 1.0);
}

TEST(WebDaemon, WebSocketClientReceivesTelemetryAndEvents) {
  TempDir dir;
  RunningDaemon d(web_config(dir));
  const std::uint16_t port = d->web_port();
  WsClient ws;
  ASSERT_TRUE(ws.connect(port));
  ASSERT_EQ(ws.handshake("http://127.0.0.1:" + std::to_string(port)), 101u);

  // Telemetry: the twin stream's body plus the last step's wall time.
  json t;
  ASSERT_TRUE(eventually(
      [&] {
        const auto m = ws.read();
        if (!m) return true;  // fails below
        t = json::parse(*m, nullptr, false);
        return t.is_object() && t.value("type", "") == "telemetry";
      },
      10s));
  ASSERT_EQ(t.value("type", ""), "telemetry") << t.dump();
  EXPECT_TRUE(t["seq"].is_number_integer());
  EXPECT_TRUE(t["t"].is_number());
  EXPECT_TRUE(t["step_us"].is_number());
  ASSERT_TRUE(t["robots"].is_array());
  ASSERT_EQ(t["robots"].size(), sim::kAgentCount);
  EXPECT_EQ(t["robots"][0]["name"], "G");
  EXPECT_EQ(t["robots"][0]["joints"].size(), 6u);

  // Events: job.start and a plate's start as the twin stream sends them.
  ASSERT_TRUE(start_job(d->status_port(), d->token(), 2));
  std::set<std::string> seen;
  std::uint64_t last_seq = 0;
  bool seq_increasing = true;
  ASSERT_TRUE(eventually(
      [&] {
        const auto m = ws.read();
        if (!m) return true;
        const json j = json::parse(*m, nullptr, false);
        if (j.value("type", "") == "event") seen.insert(j.value("event", ""));
        if (j.value("type", "") == "telemetry") {
          const auto seq = j.value("seq", std::uint64_t{0});
          seq_increasing = seq_increasing && seq > last_seq;
          last_seq = seq;
        }
        return seen.count("job.start") > 0 && seen.count("plate.start") > 0;
      },
      60s));
  EXPECT_TRUE(seen.count("job.start")) << "no job.start event";
  EXPECT_TRUE(seen.count("plate.start")) << "no plate.start event";
  EXPECT_TRUE(seq_increasing);
  const std::string text = metrics_text(port);
  EXPECT_EQ(value_or_minus(text, "hbeam_web_clients"), 1.0);
  EXPECT_GT(value_or_minus(text, "hbeam_stream_messages_sent_total{stream=\"web\"}"), 0.0);

  // Read-only: a message from the page changes nothing and is answered with an error.
  ASSERT_TRUE(ws.write(R"({"cmd":"estop","reason":"from the page"})"));
  const auto st = get(port, "/status");
  ASSERT_TRUE(st);
  EXPECT_NE(json::parse(st->body, nullptr, false).value("state", ""), "fault");
}

TEST(WebDaemon, ServesThePageAndRefusesForeignOrigins) {
  TempDir dir;
  RunningDaemon d(web_config(dir));
  const std::uint16_t port = d->web_port();
  const auto page = get(port, "/");
  ASSERT_TRUE(page);
  ASSERT_EQ(page->status, 200u) << "default web_root did not find web/";
  EXPECT_NE(page->body.find("<html"), std::string::npos);
  const auto js = get(port, "/app.js");
  ASSERT_TRUE(js);
  EXPECT_EQ(js->status, 200u);
  WsClient foreign;
  ASSERT_TRUE(foreign.connect(port));
  EXPECT_EQ(foreign.handshake("http://evil.example"), 403u);
}

TEST(WebDaemon, WebPortFlagsAndKeys) {
  const char* argv[] = {"hbeamd", "--web-port", "0", "--web-root", "/tmp"};
  const CommandLine cl = parse_command_line(5, argv);
  EXPECT_EQ(cl.config.web_port, 0);
  EXPECT_EQ(cl.config.web_root, "/tmp");
  EXPECT_EQ(DaemonConfig().web_port, 7402);
  const char* bad[] = {"hbeamd", "--web-port", "70000"};
  try {
    (void)parse_command_line(3, bad);
    ADD_FAILURE() << "--web-port 70000 accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("--web-port"), std::string::npos) << e.what();
  }
  const DaemonConfig j = DaemonConfig::from_json(
      {{"web_port", 8080}, {"web_allowed_origins", {"http://hmi.local:8080"}}, {"web_max_clients", 4}});
  EXPECT_EQ(j.web_port, 8080);
  ASSERT_EQ(j.web_allowed_origins.size(), 1u);
  EXPECT_EQ(j.web_max_clients, 4u);
  // size_t keys read from JSON (their maximum does not fit an int64).
  EXPECT_EQ(DaemonConfig::from_json({{"max_clients", 3}}).max_clients, 3u);
  EXPECT_THROW((void)DaemonConfig::from_json({{"max_clients", -3}}), ConfigError);
  EXPECT_EQ(DaemonConfig::from_json(j.to_json()).to_json(), j.to_json());
  DaemonConfig o;
  o.web_allowed_origins = {"hmi.local"};
  EXPECT_THROW(o.validate(), ConfigError);
  EXPECT_THROW((void)DaemonConfig::from_json({{"web_allowed_origins", "http://x"}}), ConfigError);
  EXPECT_THROW((void)DaemonConfig::from_json({{"web_port", -1}}), ConfigError);
  o = DaemonConfig();
  o.web_max_clients = 0;
  EXPECT_THROW(o.validate(), ConfigError);
}

}  // namespace
}  // namespace hbeam::daemon
