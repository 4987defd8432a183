#include "hbeam/daemon/prometheus.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <stdexcept>

namespace hbeam::daemon::prometheus {

using nlohmann::json;

void LatencyHistogram::observe(double seconds) noexcept {
  if (std::isnan(seconds)) return;
  if (seconds < 0.0) seconds = 0.0;
  std::size_t i = 0;
  while (i < kBounds.size() && seconds > kBounds[i]) ++i;  // le: a value equal to a bound belongs to it
  ++buckets_[i];
  ++count_;
  sum_ += seconds;
}

std::uint64_t LatencyHistogram::cumulative(std::size_t i) const noexcept {
  std::uint64_t n = 0;
  for (std::size_t b = 0; b <= std::min(i, kBuckets - 1); ++b) n += buckets_[b];
  return n;
}

bool valid_metric_name(std::string_view name) noexcept {
  if (name.empty()) return false;
  for (std::size_t i = 0; i < name.size(); ++i) {
    const char c = name[i];
    const bool alpha = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || c == '_' || c == ':';
    const bool digit = c >= '0' && c <= '9';
    if (!alpha && !(digit && i > 0)) return false;
  }
  return true;
}

bool valid_label_name(std::string_view name) noexcept {
  if (name.empty() || name.substr(0, 2) == "__") return false;
  for (std::size_t i = 0; i < name.size(); ++i) {
    const char c = name[i];
    const bool alpha = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || c == '_';
    const bool digit = c >= '0' && c <= '9';
    if (!alpha && !(digit && i > 0)) return false;
  }
  return true;
}

std::string escape_label_value(std::string_view v) {
  std::string out;
  out.reserve(v.size());
  for (const char c : v) {
    if (c == '\\') {
      out += "\\\\";
    } else if (c == '"') {
      out += "\\\"";
    } else if (c == '\n') {
      out += "\\n";
    } else {
      out.push_back(c);
    }
  }
  return out;
}

namespace {

std::string escape_help(std::string_view v) {
  std::string out;
  for (const char c : v) {
    if (c == '\\') {
      out += "\\\\";
    } else if (c == '\n') {
      out += "\\n";
    } else {
      out.push_back(c);
    }
  }
  return out;
}

const char* type_name(Type t) {
  switch (t) {
    case Type::kCounter: return "counter";
    case Type::kGauge: return "gauge";
    case Type::kHistogram: return "histogram";
  }
  return "untyped";
}

}  // namespace

std::string format_value(double v) {
  if (std::isnan(v)) return "NaN";
  if (std::isinf(v)) return v > 0 ? "+Inf" : "-Inf";
  std::array<char, 32> buf{};
  const auto r = std::to_chars(buf.data(), buf.data() + buf.size(), v);
  return std::string(buf.data(), r.ptr);
}

void Writer::family(std::string_view name, Type type, std::string_view help) {
  if (!valid_metric_name(name)) throw std::invalid_argument("prometheus: bad metric name '" + std::string(name) + "'");
  if (!families_.insert(std::string(name)).second)
    throw std::invalid_argument("prometheus: family '" + std::string(name) + "' written twice");
  out_ += "# HELP ";
  out_ += name;
  out_ += ' ';
  out_ += escape_help(help);
  out_ += "\n# TYPE ";
  out_ += name;
  out_ += ' ';
  out_ += type_name(type);
  out_ += '\n';
}

void Writer::sample(std::string_view name, const Labels& labels, double value) {
  if (!valid_metric_name(name)) throw std::invalid_argument("prometheus: bad metric name '" + std::string(name) + "'");
  out_ += name;
  if (!labels.empty()) {
    out_ += '{';
    bool first = true;
    for (const auto& [k, v] : labels) {
      if (!valid_label_name(k)) throw std::invalid_argument("prometheus: bad label name '" + k + "'");
      if (!first) out_ += ',';
      first = false;
      out_ += k;
      out_ += "=\"";
      out_ += escape_label_value(v);
      out_ += '"';
    }
    out_ += '}';
  }
  out_ += ' ';
  out_ += format_value(value);
  out_ += '\n';
}

void Writer::counter(std::string_view name, std::string_view help, double value, const Labels& labels) {
  family(name, Type::kCounter, help);
  sample(name, labels, value);
}

void Writer::gauge(std::string_view name, std::string_view help, double value, const Labels& labels) {
  family(name, Type::kGauge, help);
  sample(name, labels, value);
}

void Writer::histogram(std::string_view name, std::string_view help, const LatencyHistogram& h,
                       const Labels& labels) {
  family(name, Type::kHistogram, help);
  histogram_samples(name, h, labels);
}

void Writer::histogram_samples(std::string_view name, const LatencyHistogram& h, const Labels& labels) {
  const std::string base(name);
  Labels with_le = labels;
  with_le.emplace_back("le", "");
  for (std::size_t i = 0; i < LatencyHistogram::kBuckets; ++i) {
    with_le.back().second = i < LatencyHistogram::kBounds.size() ? format_value(LatencyHistogram::kBounds[i]) : "+Inf";
    sample(base + "_bucket", with_le, static_cast<double>(h.cumulative(i)));
  }
  sample(base + "_sum", labels, h.sum());
  sample(base + "_count", labels, static_cast<double>(h.count()));
}

namespace {

// A number at key of object j, if there is one.
std::optional<double> number(const json& j, std::string_view key) {
  if (!j.is_object()) return std::nullopt;
  const auto it = j.find(key);
  if (it == j.end() || !it->is_number()) return std::nullopt;
  return it->get<double>();
}

void counter_from(Writer& w, const json& j, std::string_view key, std::string_view name, std::string_view help) {
  if (const auto v = number(j, key)) w.counter(name, help, *v);
}

// The stations' per-link figures.
void render_links(Writer& w, const json& links) {
  if (!links.is_array() || links.empty()) return;
  auto each = [&](std::string_view name, Type type, std::string_view help, auto value_of) {
    bool started = false;
    for (const auto& l : links) {
      if (!l.is_object()) continue;
      const std::optional<double> v = value_of(l);
      if (!v) continue;
      if (!started) w.family(name, type, help);
      started = true;
      w.sample(name, {{"station", l.value("name", std::string("?"))}}, *v);
    }
  };
  each("hbeam_link_up", Type::kGauge, "1 when the station link is up.", [](const json& l) -> std::optional<double> {
    const auto it = l.find("up");
    if (it == l.end() || !it->is_boolean()) return std::nullopt;
    return it->get<bool>() ? 1.0 : 0.0;
  });
  each("hbeam_link_connects_total", Type::kCounter, "Times the station link came up.",
       [](const json& l) { return number(l, "connects"); });
  each("hbeam_link_reconnects_total", Type::kCounter, "Times the station link came up again after the first time.",
       [](const json& l) -> std::optional<double> {
         const auto c = number(l, "connects");
         if (!c) return std::nullopt;
         return std::max(0.0, *c - 1.0);
       });
  each("hbeam_link_failures_total", Type::kCounter, "Times an up station link failed.",
       [](const json& l) { return number(l, "failures"); });
  each("hbeam_frames_sent_total", Type::kCounter, "Request frames sent to the station.",
       [](const json& l) { return number(l, "frames_sent"); });
  each("hbeam_frames_received_total", Type::kCounter, "Frames received from the station.",
       [](const json& l) { return number(l, "frames_received"); });
  bool started = false;
  for (const auto& l : links) {
    if (!l.is_object()) continue;
    const auto it = l.find("frames_rejected");
    if (it == l.end() || !it->is_object()) continue;
    for (const auto& [reason, n] : it->items()) {
      if (!n.is_number()) continue;
      if (!started) w.family("hbeam_frames_rejected_total", Type::kCounter, "Frames from the station dropped, by reason.");
      started = true;
      w.sample("hbeam_frames_rejected_total", {{"station", l.value("name", std::string("?"))}, {"reason", reason}},
               n.get<double>());
    }
  }
}

void render_recent_latency(Writer& w, const json& latency) {
  if (!latency.is_object()) return;
  bool started = false;
  for (const char* phase : {"step", "read_five", "decide"}) {
    const auto it = latency.find(phase);
    if (it == latency.end() || !it->is_object()) continue;
    for (const auto& [key, q] : {std::pair{"p50_us", "0.5"}, std::pair{"p99_us", "0.99"}, std::pair{"max_us", "1"}}) {
      const auto v = number(*it, key);
      if (!v) continue;
      if (!started)
        w.family("hbeam_control_recent_duration_seconds", Type::kGauge,
                 "Quantiles of the last 2048 control steps' phases (the histograms hold all of them).");
      started = true;
      w.sample("hbeam_control_recent_duration_seconds", {{"phase", phase}, {"quantile", q}}, *v * 1e-6);
    }
  }
}

}  // namespace

std::string render_metrics(const MetricsSnapshot& s) {
  Writer w;
  const json& c = s.cell;
  if (!s.mode.empty()) {
    w.family("hbeam_cell_mode", Type::kGauge, "1 for the cell's current mode, 0 for the others.");
    for (const char* m : {"idle", "running", "paused", "fault"})
      w.sample("hbeam_cell_mode", {{"mode", m}}, s.mode == m ? 1.0 : 0.0);
  }
  counter_from(w, c, "loop_steps", "hbeam_control_steps_total", "Control steps run (all five stations read).");
  if (c.is_object() && c.contains("loop_realtime_priority") && c["loop_realtime_priority"].is_number()) {
    w.family("hbeam_control_realtime_priority", Type::kGauge, "SCHED_FIFO priority of the control loop, 0 when none.");
    w.sample("hbeam_control_realtime_priority", {}, c["loop_realtime_priority"].get<double>());
  }
  counter_from(w, c, "overruns", "hbeam_control_overruns_total", "Control ticks skipped because a step was still in flight.");
  counter_from(w, c, "late_periods", "hbeam_control_late_periods_total", "Control periods lost because a tick started late.");
  counter_from(w, c, "transit_holds", "hbeam_transit_holds_total", "Moves held for a step by the transit envelope check.");
  counter_from(w, c, "watchdog_recoveries", "hbeam_watchdog_recoveries_total", "Stations made operational again after their watchdog tripped.");
  counter_from(w, c, "refused_commands", "hbeam_commands_refused_total", "Station commands refused by the station.");
  counter_from(w, c, "moves_sent", "hbeam_moves_sent_total", "Base move commands sent.");
  counter_from(w, c, "plates_completed", "hbeam_plates_done_total", "Plates riveted and welded.");
  counter_from(w, c, "jobs_completed", "hbeam_jobs_done_total", "Jobs finished successfully.");
  counter_from(w, c, "lookaheads", "hbeam_lookaheads_total", "Lookahead predictions run.");
  counter_from(w, c, "held_steps", "hbeam_plan_held_steps_total", "Steps the scheduler's robots waited for a trailing station.");
  counter_from(w, c, "plan_waits", "hbeam_plan_waits_total", "Steps the plan waited for a station that matched none of its states.");
  counter_from(w, c, "resyncs", "hbeam_plan_resyncs_total", "Times the plan was re-based on the stations after a wait.");
  counter_from(w, c, "catch_up_steps", "hbeam_plan_catch_up_steps_total", "Plan steps taken for station steps that passed without a tick.");
  counter_from(w, c, "fallbacks", "hbeam_controller_fallbacks_total", "Times the planner took over from the configured scheduler.");
  const auto kinds = c.is_object() ? c.find("faults_by_kind") : c.end();
  if (c.is_object() && kinds != c.end() && kinds->is_object()) {
    w.family("hbeam_faults_total", Type::kCounter, "Faults latched, by kind.");
    for (const auto& [kind, n] : kinds->items())
      if (n.is_number()) w.sample("hbeam_faults_total", {{"kind", kind}}, n.get<double>());
  } else {
    counter_from(w, c, "faults_latched", "hbeam_faults_total", "Faults latched.");
  }
  if (c.is_object()) {
    if (const auto it = c.find("links"); it != c.end()) render_links(w, *it);
    if (const auto it = c.find("latency"); it != c.end()) render_recent_latency(w, *it);
  }
  if (s.histograms) {
    const CellHistograms& h = *s.histograms;
    w.histogram("hbeam_control_step_duration_seconds", "Wall time of a control step: first read sent to last command queued.", h.step);
    w.histogram("hbeam_control_read_duration_seconds", "Wall time of a step's five state reads.", h.read_five);
    w.histogram("hbeam_decision_duration_seconds", "Wall time of a step's decision: cycle, policy, shield, dispatch.", h.decide);
    w.family("hbeam_station_round_trip_seconds", Type::kHistogram, "Wall time of one station request, sent to answered.");
    for (std::size_t i = 0; i < sim::kAgentCount; ++i)
      w.histogram_samples("hbeam_station_round_trip_seconds", h.round_trip[i], {{"station", s.station_names[i]}});
  }
  if (s.twin.is_object() || s.web) {
    w.family("hbeam_twin_clients", Type::kGauge, "Digital-twin stream clients connected.");
    if (const auto v = number(s.twin, "clients")) w.sample("hbeam_twin_clients", {}, *v);
    w.family("hbeam_web_clients", Type::kGauge, "Web page (WebSocket) clients connected.");
    if (s.web) w.sample("hbeam_web_clients", {}, static_cast<double>(s.web->clients));
    w.family("hbeam_telemetry_dropped_total", Type::kCounter, "Telemetry messages replaced before a slow client read them.");
    if (const auto v = number(s.twin, "telemetry_dropped")) w.sample("hbeam_telemetry_dropped_total", {{"stream", "twin"}}, *v);
    if (s.web) w.sample("hbeam_telemetry_dropped_total", {{"stream", "web"}}, static_cast<double>(s.web->telemetry_dropped));
    w.family("hbeam_events_dropped_total", Type::kCounter, "Events dropped by a slow client's full queue.");
    if (const auto v = number(s.twin, "events_dropped")) w.sample("hbeam_events_dropped_total", {{"stream", "twin"}}, *v);
    if (s.web) w.sample("hbeam_events_dropped_total", {{"stream", "web"}}, static_cast<double>(s.web->events_dropped));
    w.family("hbeam_stream_messages_sent_total", Type::kCounter, "Messages written to stream clients, summed over clients.");
    const auto ts = number(s.twin, "telemetry_sent");
    const auto es = number(s.twin, "events_sent");
    if (ts || es) w.sample("hbeam_stream_messages_sent_total", {{"stream", "twin"}}, ts.value_or(0) + es.value_or(0));
    if (s.web) w.sample("hbeam_stream_messages_sent_total", {{"stream", "web"}}, static_cast<double>(s.web->sent));
  }
  if (s.mqtt.is_object()) {
    if (const auto it = s.mqtt.find("connected"); it != s.mqtt.end() && it->is_boolean())
      w.gauge("hbeam_mqtt_connected", "1 while the Sparkplug edge node has a session with the broker.", it->get<bool>() ? 1 : 0);
    counter_from(w, s.mqtt, "connects", "hbeam_mqtt_connects_total", "MQTT sessions established with the broker.");
    counter_from(w, s.mqtt, "connect_failures", "hbeam_mqtt_connect_failures_total", "MQTT connects refused, timed out or failed.");
    counter_from(w, s.mqtt, "disconnects", "hbeam_mqtt_disconnects_total", "MQTT sessions lost or closed.");
    counter_from(w, s.mqtt, "published", "hbeam_mqtt_published_total", "Sparkplug messages handed to the broker's socket.");
    counter_from(w, s.mqtt, "dropped", "hbeam_mqtt_dropped_total", "Sparkplug messages dropped: the bounded queue was full or the session ended.");
    counter_from(w, s.mqtt, "received", "hbeam_mqtt_received_total", "MQTT messages received (commands).");
    counter_from(w, s.mqtt, "births", "hbeam_mqtt_births_total", "NBIRTH sets published (each session, each rebirth).");
    counter_from(w, s.mqtt, "commands", "hbeam_mqtt_commands_total", "NCMD and DCMD messages received.");
    counter_from(w, s.mqtt, "commands_refused", "hbeam_mqtt_commands_refused_total", "Plant commands refused before the control protocol (bad, retained, no id, a DCMD write).");
    counter_from(w, s.mqtt, "device_commands_refused", "hbeam_mqtt_device_commands_refused_total", "DCMD writes to a robot's metrics refused: the cell's scheduler alone moves the robots.");
    counter_from(w, s.mqtt, "device_rebirths", "hbeam_mqtt_device_rebirths_total", "DBIRTHs published again on a Device Control/Rebirth.");
    counter_from(w, s.mqtt, "bd_seq_save_failures", "hbeam_mqtt_bd_seq_save_failures_total", "Times the bdSeq file beside the record could not be written.");
    counter_from(w, s.mqtt, "commands_duplicate", "hbeam_mqtt_commands_duplicate_total", "Plant commands whose id was seen: answered again, not run.");
  }
  return w.text();
}

}  // namespace hbeam::daemon::prometheus
