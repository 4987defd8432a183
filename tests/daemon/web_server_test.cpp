// The web server on its own io_context thread with fake callbacks, over loopback, driven by a Beast
// client: /metrics as Prometheus text, /healthz, /status, static files and path traversal, method and
// garbage errors, the /ws origin check, fan-out, the read-only rule and the slow-client rule.
// Also the exposition writer, the histogram and the helpers on their own.

#include "hbeam/daemon/web_server.hpp"  // first: Asio headers

#include "hbeam/daemon/detail/beast.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <fstream>
#include <future>
#include <map>
#include <regex>
#include <sstream>
#include <thread>

#include "hbeam/daemon/health_check.hpp"
#include "hbeam/daemon/prometheus.hpp"
#include "test_support.hpp"
#include "web_test_support.hpp"

namespace hbeam::daemon {
namespace {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace fs = std::filesystem;
using asio::ip::tcp;
using nlohmann::json;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;
using test::TempDir;

using namespace test::web;  // kDeadline, the HTTP and WebSocket clients, the Prometheus text checks

// ---------------------------------------------------------------------------------------------------
// A WebServer on its own thread; every call into it runs on that thread.

class Harness {
 public:
  explicit Harness(WebServer::Options options, WebServer::Callbacks callbacks = {}) {
    if (!callbacks.status) callbacks.status = [] { return json{{"state", "idle"}, {"job", nullptr}}; };
    if (!callbacks.metrics_text) callbacks.metrics_text = [] { return std::string("# HELP x y\n# TYPE x gauge\nx 1\n"); };
    if (!callbacks.health) callbacks.health = [this]() -> std::optional<std::string> { return unhealthy_; };
    server_ = std::make_unique<WebServer>(io_, tcp::endpoint(asio::ip::make_address_v4("127.0.0.1"), 0),
                                          std::move(options), std::move(callbacks));
    port_ = server_->local_endpoint().port();
    server_->start();
    thread_ = std::thread([this] { io_.run(); });
  }
  ~Harness() {
    try {
      on_server([this] { server_->stop(); });
    } catch (const std::exception&) {
      // the thread is stopped below either way
    }
    work_.reset();
    io_.stop();
    if (thread_.joinable()) thread_.join();
  }
  Harness(const Harness&) = delete;
  Harness& operator=(const Harness&) = delete;

  /// Runs f on the server's thread and returns its result (bounded wait).
  template <class F>
  auto on_server(F f) -> decltype(f()) {
    using R = decltype(f());
    auto task = std::make_shared<std::packaged_task<R()>>(std::move(f));
    auto fut = task->get_future();
    asio::post(io_, [task] { (*task)(); });
    if (fut.wait_for(10s) != std::future_status::ready) throw std::runtime_error("server thread does not answer");
    return fut.get();
  }
  WebServer::Counters counters() { return on_server([this] { return server_->counters(); }); }
  void publish(std::string line) { on_server([this, line] { server_->publish(line); }); }
  void set_unhealthy(std::optional<std::string> reason) { on_server([this, reason] { unhealthy_ = reason; }); }
  /// Waits (bounded) until pred(counters()) holds.
  template <class Pred>
  bool wait_for(Pred pred, std::chrono::milliseconds limit = 10s) {
    const auto end = Clock::now() + limit;
    while (Clock::now() < end) {
      if (pred(counters())) return true;
      std::this_thread::sleep_for(10ms);
    }
    return pred(counters());
  }
  [[nodiscard]] std::uint16_t port() const { return port_; }

 private:
  asio::io_context io_;
  asio::executor_work_guard<asio::io_context::executor_type> work_{asio::make_work_guard(io_)};
  std::unique_ptr<WebServer> server_;
  std::optional<std::string> unhealthy_;  // server thread only
  std::thread thread_;
  std::uint16_t port_ = 0;
};

WebServer::Options options_for(const fs::path& root = {}) {
  WebServer::Options o;
  o.web_root = root;
  o.allowed_origins = {"http://allowed.example:8080"};
  o.read_timeout = 3000ms;
  o.write_timeout = 3000ms;
  o.idle_timeout = 10000ms;
  return o;
}


json fake_cell_metrics(std::uint64_t steps) {
  return {{"loop_steps", steps},
          {"overruns", 1},
          {"transit_holds", 2},
          {"watchdog_recoveries", 0},
          {"refused_commands", 0},
          {"moves_sent", 40},
          {"plates_completed", 5},
          {"jobs_completed", 1},
          {"faults_by_kind", {{"estop", 1}, {"link_lost", 2}}},
          {"lookaheads", 7},
          {"fallbacks", 1},
          {"resyncs", 4},
          {"links",
           json::array({{{"name", "G"}, {"up", true}, {"connects", 2}, {"failures", 1}},
                        {{"name", "W\"1\\\n"}, {"up", false}, {"connects", 0}, {"failures", 0},
                         {"frames_sent", 10}, {"frames_received", 9},
                         {"frames_rejected", {{"crc", 1}, {"stale", 2}}}}})},
          {"latency",
           {{"read_five", {{"count", 3}, {"p50_us", 120}, {"p99_us", 300}, {"max_us", 400}}},
            {"decide", {{"count", 0}}},
            {"step", {{"count", 3}, {"p50_us", 200}, {"p99_us", 500}, {"max_us", 900}}}}}};
}

TEST(Prometheus, WriterEscapesAndChecksNames) {
  prometheus::Writer w;
  w.counter("hbeam_x_total", "Help with \\ and\nnewline.", 3, {{"reason", "a\"b\\c\nd"}});
  EXPECT_EQ(w.text(),
            "# HELP hbeam_x_total Help with \\\\ and\\nnewline.\n# TYPE hbeam_x_total counter\n"
            "hbeam_x_total{reason=\"a\\\"b\\\\c\\nd\"} 3\n");
  EXPECT_THROW(w.gauge("hbeam_x_total", "again", 1), std::invalid_argument);
  EXPECT_THROW(w.gauge("1bad", "bad", 1), std::invalid_argument);
  EXPECT_THROW(w.gauge("hbeam_ok", "bad label", 1, {{"bad-label", "v"}}), std::invalid_argument);
  EXPECT_EQ(prometheus::format_value(0.25), "0.25");
  EXPECT_EQ(prometheus::format_value(12), "12");
  EXPECT_EQ(prometheus::format_value(std::numeric_limits<double>::infinity()), "+Inf");
  EXPECT_EQ(prometheus::format_value(std::nan("")), "NaN");
}

TEST(Prometheus, HistogramIsCumulativeWithSumAndCount) {
  prometheus::LatencyHistogram h;
  h.observe(0.00005);  // exactly on the first bound: belongs to it
  h.observe(0.0003);
  h.observe(std::chrono::milliseconds(20));
  h.observe(100.0);    // +Inf only
  h.observe(-1.0);     // counts as 0
  h.observe(std::nan(""));  // ignored
  EXPECT_EQ(h.count(), 5U);
  EXPECT_EQ(h.cumulative(0), 2U);
  EXPECT_EQ(h.cumulative(prometheus::LatencyHistogram::kBounds.size() - 1), 4U);
  EXPECT_EQ(h.cumulative(prometheus::LatencyHistogram::kBounds.size()), 5U);
  EXPECT_NEAR(h.sum(), 100.02035, 1e-9);
  prometheus::Writer w;
  w.histogram("hbeam_t_seconds", "t", h, {{"station", "W1"}});
  std::string bad;
  EXPECT_TRUE(parses_as_prometheus(w.text(), bad)) << bad;
  EXPECT_EQ(sample_value(w.text(), "hbeam_t_seconds_bucket{station=\"W1\",le=\"+Inf\"}"), 5.0);
  EXPECT_EQ(sample_value(w.text(), "hbeam_t_seconds_bucket{station=\"W1\",le=\"5e-05\"}"), 2.0);
  EXPECT_EQ(sample_value(w.text(), "hbeam_t_seconds_count{station=\"W1\"}"), 5.0);
}

TEST(Prometheus, RenderReadsTheCellMetrics) {
  prometheus::CellHistograms hist;
  for (int i = 0; i < 100; ++i) hist.step.observe(0.001 * i);
  hist.round_trip[2].observe(0.002);
  prometheus::MetricsSnapshot s;
  s.cell = fake_cell_metrics(123);
  s.mode = "running";
  s.histograms = &hist;
  s.twin = {{"clients", 2}, {"telemetry_dropped", 4}, {"events_dropped", 1}, {"telemetry_sent", 10}, {"events_sent", 3}};
  s.web = prometheus::ServerFigures{1, 5, 0, 8};
  const std::string text = prometheus::render_metrics(s);
  std::string bad;
  ASSERT_TRUE(parses_as_prometheus(text, bad)) << bad << "\n" << text;
  EXPECT_EQ(sample_value(text, "hbeam_control_steps_total"), 123.0);
  EXPECT_EQ(sample_value(text, "hbeam_plates_done_total"), 5.0);
  EXPECT_EQ(sample_value(text, "hbeam_jobs_done_total"), 1.0);
  EXPECT_EQ(sample_value(text, "hbeam_controller_fallbacks_total"), 1.0);
  EXPECT_EQ(sample_value(text, "hbeam_plan_resyncs_total"), 4.0);
  EXPECT_EQ(sample_value(text, "hbeam_faults_total{kind=\"link_lost\"}"), 2.0);
  EXPECT_EQ(sample_value(text, "hbeam_link_reconnects_total{station=\"G\"}"), 1.0);
  EXPECT_EQ(sample_value(text, "hbeam_frames_rejected_total{station=\"W\\\"1\\\\\\n\",reason=\"stale\"}"), 2.0);
  EXPECT_EQ(sample_value(text, "hbeam_cell_mode{mode=\"running\"}"), 1.0);
  EXPECT_EQ(sample_value(text, "hbeam_control_step_duration_seconds_count"), 100.0);
  EXPECT_EQ(sample_value(text, "hbeam_station_round_trip_seconds_count{station=\"W2\"}"), 1.0);
  EXPECT_EQ(sample_value(text, "hbeam_twin_clients"), 2.0);
  EXPECT_EQ(sample_value(text, "hbeam_web_clients"), 1.0);
  EXPECT_EQ(sample_value(text, "hbeam_telemetry_dropped_total{stream=\"web\"}"), 5.0);
  EXPECT_NEAR(*sample_value(text, "hbeam_control_recent_duration_seconds{phase=\"step\",quantile=\"0.99\"}"), 0.0005,
              1e-12);
  // Cumulative buckets never decrease.
  double prev = -1;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("hbeam_control_step_duration_seconds_bucket", 0) != 0) continue;
    const double v = std::stod(line.substr(line.rfind(' ') + 1));
    EXPECT_GE(v, prev) << line;
    prev = v;
  }
  // Without faults_by_kind, the total is unlabelled; an empty snapshot renders nothing at all.
  json c = fake_cell_metrics(1);
  c.erase("faults_by_kind");
  c["faults_latched"] = 4;
  prometheus::MetricsSnapshot s2;
  s2.cell = c;
  EXPECT_EQ(sample_value(prometheus::render_metrics(s2), "hbeam_faults_total"), 4.0);
  EXPECT_EQ(prometheus::render_metrics({}), "");
}

TEST(WebHelpers, TopLevelType) {
  EXPECT_EQ(top_level_type(R"({"type":"telemetry","seq":1})"), "telemetry");
  EXPECT_EQ(top_level_type(R"({"robots":[{"type":"x"}],"seq":1,"t":0.5,"type":"telemetry"})"), "telemetry");
  EXPECT_EQ(top_level_type(R"( { "a" : {"type":"no"}, "s":"\"type\":\"no\"", "type" : "event" })"), "event");
  EXPECT_EQ(top_level_type(R"({"a":"type","b":1})"), std::nullopt);
  EXPECT_EQ(top_level_type(R"({"type":3})"), std::nullopt);
  EXPECT_EQ(top_level_type(R"([{"type":"telemetry"}])"), std::nullopt);
  EXPECT_EQ(top_level_type("not json"), std::nullopt);
  EXPECT_EQ(top_level_type(R"({"type":"tele)"), std::nullopt);
  EXPECT_EQ(top_level_type(""), std::nullopt);
}

TEST(WebHelpers, StaticPathsStayInsideTheRoot) {
  TempDir dir;
  const fs::path root = fs::path(dir.file("web"));
  fs::create_directories(root / "sub");
  std::ofstream(root / "index.html") << "i";
  std::ofstream(root / "sub" / "a.js") << "a";
  const fs::path canon = fs::canonical(root);
  EXPECT_EQ(resolve_static_path(root, "/"), canon / "index.html");
  EXPECT_EQ(resolve_static_path(root, "/index.html?x=1#f"), canon / "index.html");
  EXPECT_EQ(resolve_static_path(root, "/sub/a%2Ejs"), canon / "sub" / "a.js");
  EXPECT_EQ(resolve_static_path(root, "/sub"), canon / "sub" / "index.html");
  for (const char* bad : {"/../x", "/sub/../../x", "/%2e%2e/x", "/..%2fx", "/sub/..%5c..%5cx", "/a%00b", "/%zz",
                          "x", "", "/..", "/sub/.."})
    EXPECT_EQ(resolve_static_path(root, bad), std::nullopt) << bad;
  EXPECT_EQ(content_type_for("a.JS"), "text/javascript; charset=utf-8");
  EXPECT_EQ(content_type_for("style.css"), "text/css; charset=utf-8");
  EXPECT_EQ(content_type_for("index.html"), "text/html; charset=utf-8");
  EXPECT_EQ(content_type_for("blob"), "application/octet-stream");
}

TEST(HealthCheck, LinksUpAndLoopStepping) {
  HealthCheck check(1000ms);
  const auto t0 = HealthCheck::Clock::now();
  json m = {{"loop_steps", 5}, {"links", json::array({{{"name", "G"}, {"up", true}}, {{"name", "W3"}, {"up", true}}})}};
  EXPECT_EQ(check(m, t0), std::nullopt);
  EXPECT_EQ(check(m, t0 + 900ms), std::nullopt);
  EXPECT_EQ(check(m, t0 + 1500ms).value_or(""), "control loop stalled: no step for 1500 ms");
  m["loop_steps"] = 6;
  EXPECT_EQ(check(m, t0 + 1600ms), std::nullopt);
  m["links"][1]["up"] = false;
  EXPECT_EQ(check(m, t0 + 5000ms).value_or(""), "station link down: W3");
  m["links"][1]["up"] = true;
  EXPECT_EQ(check(m, t0 + 5100ms), std::nullopt);  // the loop had no chance to step yet
  EXPECT_EQ(check(json::object(), t0).value_or(""), "no station links reported");
  EXPECT_EQ(check(json(), t0).value_or(""), "no cell metrics");
}

// ---------------------------------------------------------------------------------------------------
// Over HTTP.

TEST(WebServer, MetricsParseAsPrometheusText) {
  std::uint64_t steps = 10;  // server thread only
  WebServer::Callbacks cb;
  cb.metrics_text = [&steps] {
    prometheus::MetricsSnapshot s;
    s.cell = fake_cell_metrics(steps);
    s.mode = "idle";
    steps += 5;
    return prometheus::render_metrics(s);
  };
  Harness h(options_for(), cb);
  auto r = get(h.port(), "/metrics");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200U);
  EXPECT_EQ(r->headers["Content-Type"].rfind("text/plain; version=0.0.4", 0), 0U) << r->headers["Content-Type"];
  std::string bad;
  EXPECT_TRUE(parses_as_prometheus(r->body, bad)) << bad;
  auto r2 = get(h.port(), "/metrics");
  ASSERT_TRUE(r2);
  EXPECT_GT(*sample_value(r2->body, "hbeam_control_steps_total"), *sample_value(r->body, "hbeam_control_steps_total"));
}

TEST(WebServer, HealthzAnswers200Or503WithTheReason) {
  Harness h(options_for());
  auto r = get(h.port(), "/healthz");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200U);
  EXPECT_EQ(r->body, "ok\n");
  h.set_unhealthy("station link W3 is down");
  r = get(h.port(), "/healthz");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 503U);
  EXPECT_EQ(r->body, "station link W3 is down\n");
  h.set_unhealthy(std::nullopt);
  r = get(h.port(), "/healthz?probe=1");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200U);
}

TEST(WebServer, StatusRouteReturnsTheCallbacksJson) {
  WebServer::Callbacks cb;
  cb.status = [] { return json{{"state", "running"}, {"job", {{"plates", json::array({{{"y", 1.5}, {"side", 0}}})}}}}; };
  Harness h(options_for(), cb);
  auto r = get(h.port(), "/status");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200U);
  EXPECT_EQ(r->headers["Content-Type"], "application/json");
  const json j = json::parse(r->body, nullptr, false);
  ASSERT_FALSE(j.is_discarded());
  EXPECT_EQ(j["state"], "running");
  EXPECT_EQ(j["job"]["plates"][0]["y"], 1.5);
}

TEST(WebServer, ServesStaticFilesAndRefusesTraversal) {
  TempDir dir;
  const fs::path root = fs::path(dir.file("web"));
  fs::create_directories(root / "css");
  std::ofstream(root / "index.html") << "<!doctype html><title>twin</title>";
  std::ofstream(root / "app.js") << "console.log(1);";
  std::ofstream(root / "css" / "style.css") << "body{}";
  std::ofstream(dir.file("secret.txt")) << "TOP-SECRET";
  fs::create_symlink(dir.file("secret.txt"), root / "link.txt");
  Harness h(options_for(root));

  auto r = get(h.port(), "/");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200U);
  EXPECT_EQ(r->body, "<!doctype html><title>twin</title>");
  EXPECT_EQ(r->headers["Content-Type"], "text/html; charset=utf-8");
  EXPECT_FALSE(r->headers["Content-Security-Policy"].empty());
  r = get(h.port(), "/app.js");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200U);
  EXPECT_EQ(r->headers["Content-Type"], "text/javascript; charset=utf-8");
  r = get(h.port(), "/css/style.css");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->headers["Content-Type"], "text/css; charset=utf-8");
  r = get(h.port(), "/missing.js");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 404U);

  for (const char* bad : {"/../secret.txt", "/css/../../secret.txt", "/%2e%2e/secret.txt", "/..%2fsecret.txt",
                          "/link.txt", "/css/..%5c..%5csecret.txt"}) {
    r = get(h.port(), bad);
    ASSERT_TRUE(r) << bad;
    EXPECT_TRUE(r->status == 400U || r->status == 404U) << bad << " -> " << r->status;
    EXPECT_EQ(r->body.find("TOP-SECRET"), std::string::npos) << bad;
  }
}

TEST(WebServer, NonGetIs405AndGarbageIs400) {
  Harness h(options_for());
  auto r = http_request(h.port(), http::verb::post, "/metrics");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 405U);
  EXPECT_EQ(r->headers["Allow"], "GET");
  r = http_request(h.port(), http::verb::delete_, "/");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 405U);
  EXPECT_EQ(raw_exchange(h.port(), "HELLO THERE\r\n\r\n").rfind("HTTP/1.1 400", 0), 0U);
  EXPECT_EQ(raw_exchange(h.port(), "GET /metrics HTTP/9.9\r\n\r\n").rfind("HTTP/1.1 400", 0), 0U);
  EXPECT_EQ(raw_exchange(h.port(), std::string("\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03", 11)).rfind("HTTP/1.1 400", 0),
            0U);
  EXPECT_EQ(raw_exchange(h.port(), "GET http://evil/ HTTP/1.1\r\nHost: x\r\n\r\n").rfind("HTTP/1.1 400", 0), 0U);
  const std::string big_header = "GET / HTTP/1.1\r\nHost: x\r\nX-Big: " + std::string(20000, 'a') + "\r\n\r\n";
  EXPECT_EQ(raw_exchange(h.port(), big_header).rfind("HTTP/1.1 431", 0), 0U);
  r = get(h.port(), "/ws");  // a plain GET, no upgrade
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 426U);
  // The server still answers after all that.
  r = get(h.port(), "/healthz");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200U);
  EXPECT_GE(h.counters().http_errors, 7U);
}

// ---------------------------------------------------------------------------------------------------
// Over WebSocket.

TEST(WebServer, WebSocketOriginIsChecked) {
  Harness h(options_for());
  {
    WsClient c;
    ASSERT_TRUE(c.connect(h.port()));
    EXPECT_EQ(c.handshake(std::string("http://evil.example")), 403U);
  }
  {
    WsClient c;
    ASSERT_TRUE(c.connect(h.port()));
    EXPECT_EQ(c.handshake(std::string("http://allowed.example:8080")), 101U);
  }
  {
    WsClient c;  // the page's own origin
    ASSERT_TRUE(c.connect(h.port()));
    EXPECT_EQ(c.handshake("http://127.0.0.1:" + std::to_string(h.port())), 101U);
  }
  {
    WsClient c;  // no Origin: not a browser
    ASSERT_TRUE(c.connect(h.port()));
    EXPECT_EQ(c.handshake(std::nullopt), 101U);
  }
  {
    WsClient c;
    ASSERT_TRUE(c.connect(h.port()));
    EXPECT_EQ(c.handshake(std::nullopt, "/other"), 404U);
  }
  EXPECT_GE(h.counters().ws_refused, 1U);
}

TEST(WebServer, PublishedMessagesReachEveryClientAndClientMessagesAreRefused) {
  Harness h(options_for());
  WsClient a;
  WsClient b;
  ASSERT_TRUE(a.connect(h.port()));
  ASSERT_TRUE(b.connect(h.port()));
  ASSERT_EQ(a.handshake(std::nullopt), 101U);
  ASSERT_EQ(b.handshake(std::nullopt), 101U);
  ASSERT_TRUE(h.wait_for([](const WebServer::Counters& c) { return c.clients == 2; }));
  const std::string telemetry =
      R"({"mode":"running","robots":[{"joints":[0,0,0,0,0,0],"name":"G","state":"OPERATIONAL","y":1.0}],"seq":7,"step":3,"t":0.3,"type":"telemetry"})";
  h.publish(telemetry + "\n");
  h.publish(R"({"event":"plate.done","plate":2,"type":"event"})");
  for (WsClient* c : {&a, &b}) {
    const auto m1 = c->read();
    const auto m2 = c->read();
    ASSERT_TRUE(m1 && m2);
    EXPECT_EQ(*m1, telemetry);  // newline removed, text unchanged
    EXPECT_EQ(json::parse(*m2)["event"], "plate.done");
  }
  // Read-only: anything a client sends is answered with an error and never acted upon.
  ASSERT_TRUE(a.write(R"({"type":"alert","reason":"stop the cell"})"));
  const auto reply = a.read();
  ASSERT_TRUE(reply);
  const json r = json::parse(*reply);
  EXPECT_EQ(r["type"], "error");
  EXPECT_NE(r["error"].get<std::string>().find("read-only"), std::string::npos);
  EXPECT_EQ(h.counters().client_messages, 1U);
  // An oversized message closes the client (1009 message too big).
  ASSERT_TRUE(b.write(std::string(10000, 'x')));
  EXPECT_FALSE(b.read());
  EXPECT_TRUE(h.wait_for([](const WebServer::Counters& c) { return c.clients == 1; }));
  EXPECT_GE(h.counters().sent, 5U);
}

TEST(WebServer, TooManyClientsGet503) {
  auto o = options_for();
  o.max_clients = 1;
  Harness h(o);
  WsClient a;
  ASSERT_TRUE(a.connect(h.port()));
  ASSERT_EQ(a.handshake(std::nullopt), 101U);
  ASSERT_TRUE(h.wait_for([](const WebServer::Counters& c) { return c.clients == 1; }));
  WsClient b;
  ASSERT_TRUE(b.connect(h.port()));
  EXPECT_EQ(b.handshake(std::nullopt), 503U);
}

TEST(WebServer, ClientThatNeverReadsGetsDropsAndBoundedMemory) {
  auto o = options_for();
  o.max_queued_events = 16;
  o.send_buffer_bytes = 4096;
  o.write_timeout = 60000ms;  // not closed during the test: the queue bound alone holds memory
  Harness h(o);
  WsClient slow;
  ASSERT_TRUE(slow.connect(h.port(), 4096));
  ASSERT_EQ(slow.handshake(std::nullopt), 101U);
  ASSERT_TRUE(h.wait_for([](const WebServer::Counters& c) { return c.clients == 1; }));
  const std::string pad(2000, 'p');
  for (int i = 0; i < 1000; ++i) {
    h.publish(R"({"type":"event","event":"e)" + std::to_string(i) + R"(","pad":")" + pad + R"("})");
    h.publish(R"({"type":"telemetry","seq":)" + std::to_string(i) + R"(,"pad":")" + pad + R"("})");
  }
  const auto c = h.counters();
  EXPECT_EQ(c.clients, 1U);
  EXPECT_GT(c.events_dropped, 0U);
  EXPECT_GT(c.telemetry_dropped, 0U);
  EXPECT_EQ(c.dropped, c.events_dropped + c.telemetry_dropped);
  EXPECT_LE(c.max_queued, o.max_queued_events + 1);
  EXPECT_LT(c.sent, 2000U);
  // The server is not slowed down for everyone else.
  auto r = get(h.port(), "/healthz");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200U);
}

TEST(WebServer, ClientThatNeverReadsIsClosedByTheWriteDeadline) {
  auto o = options_for();
  o.max_queued_events = 8;
  o.send_buffer_bytes = 4096;
  o.write_timeout = 300ms;
  Harness h(o);
  WsClient slow;
  ASSERT_TRUE(slow.connect(h.port(), 4096));
  ASSERT_EQ(slow.handshake(std::nullopt), 101U);
  ASSERT_TRUE(h.wait_for([](const WebServer::Counters& c) { return c.clients == 1; }));
  const std::string pad(4000, 'p');
  for (int i = 0; i < 400; ++i) h.publish(R"({"type":"event","pad":")" + pad + R"("})");
  EXPECT_TRUE(h.wait_for([](const WebServer::Counters& c) { return c.clients == 0 && c.closed_slow == 1; }));
}

TEST(WebServer, OwnTelemetryTimerBuildsOnlyForListeners) {
  auto o = options_for();
  o.telemetry_period = 10ms;
  WebServer::Callbacks cb;
  int built = 0;  // server thread only
  cb.telemetry = [&built] {
    ++built;
    return json{{"t", 1.0}, {"robots", json::array()}};
  };
  Harness h(o, cb);
  std::this_thread::sleep_for(100ms);
  EXPECT_EQ(h.on_server([&built] { return built; }), 0);
  WsClient a;
  ASSERT_TRUE(a.connect(h.port()));
  ASSERT_EQ(a.handshake(std::nullopt), 101U);
  const auto m = a.read();
  ASSERT_TRUE(m);
  const json j = json::parse(*m);
  EXPECT_EQ(j["type"], "telemetry");
  EXPECT_GE(j["seq"].get<int>(), 1);
}

TEST(WebServer, StopClosesEverything) {
  auto h = std::make_unique<Harness>(options_for());
  WsClient a;
  ASSERT_TRUE(a.connect(h->port()));
  ASSERT_EQ(a.handshake(std::nullopt), 101U);
  ASSERT_TRUE(h->wait_for([](const WebServer::Counters& c) { return c.clients == 1; }));
  h.reset();
  EXPECT_FALSE(a.read(2000ms));
}

TEST(WebServer, BadOptionsAreRefused) {
  asio::io_context io;
  auto o = options_for();
  o.max_clients = 0;
  EXPECT_THROW(WebServer(io, tcp::endpoint(asio::ip::make_address_v4("127.0.0.1"), 0), o, {}), std::invalid_argument);
  o = options_for("/nonexistent/web/root");
  EXPECT_THROW(WebServer(io, tcp::endpoint(asio::ip::make_address_v4("127.0.0.1"), 0), o, {}), std::invalid_argument);
}

}  // namespace
}  // namespace hbeam::daemon
