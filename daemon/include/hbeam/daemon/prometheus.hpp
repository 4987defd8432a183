#pragma once
/// @file Prometheus text exposition (format 0.0.4): a small writer, a fixed-bucket latency histogram
/// whose observe() allocates nothing (it runs on the control loop), and the cell's /metrics page.

#include <array>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "hbeam/sim/cell_state.hpp"

namespace hbeam::daemon::prometheus {

/// Content-Type of the text exposition.
inline constexpr std::string_view kContentType = "text/plain; version=0.0.4; charset=utf-8";

/// Label pairs of one sample, in the order written.
using Labels = std::vector<std::pair<std::string, std::string>>;

/// The metric types the writer emits.
enum class Type { kCounter, kGauge, kHistogram };

/// A latency histogram with fixed upper bounds in seconds. observe() is allocation-free and O(buckets);
/// not thread-safe (the cell's thread owns it).
class LatencyHistogram {
 public:
  /// Upper bounds (seconds) of the finite buckets: 50 us to 5 s, covering a loop step to a slow link.
  static constexpr std::array<double, 16> kBounds = {0.00005, 0.0001, 0.00025, 0.0005, 0.001, 0.0025,
                                                     0.005,   0.01,   0.025,   0.05,   0.1,   0.25,
                                                     0.5,     1.0,    2.5,     5.0};
  /// Buckets including +Inf.
  static constexpr std::size_t kBuckets = kBounds.size() + 1;

  /// Records one duration in seconds (negative counts as 0; NaN is ignored).
  void observe(double seconds) noexcept;
  /// Records one duration.
  void observe(std::chrono::nanoseconds d) noexcept { observe(static_cast<double>(d.count()) * 1e-9); }
  /// Observations whose value is <= kBounds[i] (i < kBounds.size()), or all of them (i == kBounds.size()).
  [[nodiscard]] std::uint64_t cumulative(std::size_t i) const noexcept;
  /// Number of observations.
  [[nodiscard]] std::uint64_t count() const noexcept { return count_; }
  /// Sum of the observations, seconds.
  [[nodiscard]] double sum() const noexcept { return sum_; }

 private:
  std::array<std::uint64_t, kBuckets> buckets_{};  // per bucket, not cumulative
  std::uint64_t count_ = 0;
  double sum_ = 0.0;
};

/// The cell's latency histograms (owned by the cell, read by render_metrics).
struct CellHistograms {
  LatencyHistogram step;      ///< a full control step: first read sent to last command queued
  LatencyHistogram read_five; ///< the five state reads of a step
  LatencyHistogram decide;    ///< production cycle, policy, shield and dispatch of a step
  std::array<LatencyHistogram, sim::kAgentCount> round_trip{};  ///< one station request, per station (G, W1..W4)
};

/// Writes the text exposition. Names and label names are checked (std::invalid_argument on a bad one or
/// on a family declared twice: programming errors); label values and HELP texts are escaped.
class Writer {
 public:
  /// Starts a family: its # HELP and # TYPE lines. Its samples follow.
  void family(std::string_view name, Type type, std::string_view help);
  /// One sample line `name{labels} value` (name may carry a _bucket/_sum/_count suffix).
  void sample(std::string_view name, const Labels& labels, double value);
  /// A family with one counter sample.
  void counter(std::string_view name, std::string_view help, double value, const Labels& labels = {});
  /// A family with one gauge sample.
  void gauge(std::string_view name, std::string_view help, double value, const Labels& labels = {});
  /// A family with one histogram.
  void histogram(std::string_view name, std::string_view help, const LatencyHistogram& h, const Labels& labels = {});
  /// The _bucket (cumulative, le="..." added to labels), _sum and _count lines of one histogram series of
  /// a family already started with Type::kHistogram.
  void histogram_samples(std::string_view name, const LatencyHistogram& h, const Labels& labels = {});
  /// The text so far.
  [[nodiscard]] const std::string& text() const noexcept { return out_; }

 private:
  std::string out_;
  std::set<std::string, std::less<>> families_;
};

/// A sample value as the format writes it: shortest round-trip decimal, "NaN", "+Inf", "-Inf".
[[nodiscard]] std::string format_value(double v);
/// A label value escaped (backslash, double quote, newline).
[[nodiscard]] std::string escape_label_value(std::string_view v);
/// True when name matches [a-zA-Z_:][a-zA-Z0-9_:]*.
[[nodiscard]] bool valid_metric_name(std::string_view name) noexcept;
/// True when name matches [a-zA-Z_][a-zA-Z0-9_]* and does not start with "__".
[[nodiscard]] bool valid_label_name(std::string_view name) noexcept;

/// Figures of a client-facing server (web page clients) for the exposition.
struct ServerFigures {
  std::uint64_t clients = 0;            ///< connected now
  std::uint64_t telemetry_dropped = 0;  ///< telemetry replaced before it was written
  std::uint64_t events_dropped = 0;     ///< events dropped by full queues
  std::uint64_t sent = 0;               ///< messages written
};

/// What the /metrics page is rendered from. Every part may be missing: its families are left out.
struct MetricsSnapshot {
  /// Cell::metrics(). Keys read (a missing key leaves its family out):
  ///   loop_steps, overruns, late_periods, transit_holds, watchdog_recoveries, refused_commands,
  ///   moves_sent, plates_completed, jobs_completed, lookaheads            -> counters
  ///   faults_latched (unlabelled) or faults_by_kind {kind: n}            -> hbeam_faults_total
  ///   links[] {name, up, connects, failures}                              -> link gauges/counters
  ///   links[] optional frames_sent, frames_received, frames_rejected {reason: n} -> frame counters
  ///   latency {read_five, decide, step} {p50_us, p99_us, max_us}         -> recent-quantile gauges
  nlohmann::json cell;
  /// Cell::status()'s "state" ("idle", "running", "paused", "fault"), empty when unknown.
  std::string mode;
  /// The cell's histograms; null leaves the histogram families out.
  const CellHistograms* histograms = nullptr;
  /// Station names in agent order for the round-trip histograms' station label.
  std::array<std::string, sim::kAgentCount> station_names{"G", "W1", "W2", "W3", "W4"};
  /// TwinServer::metrics(). Keys read: clients, telemetry_dropped, events_dropped, telemetry_sent, events_sent.
  nlohmann::json twin;
  /// The web server's figures.
  std::optional<ServerFigures> web;
  /// MqttEdgeNode::metrics() (null when the edge node is off). Keys read: connected, connects,
  /// connect_failures, disconnects, published, dropped, received, births, commands, commands_refused,
  /// commands_duplicate.
  nlohmann::json mqtt;
};

/// Renders the exposition of snapshot (families named hbeam_*, units in the names).
[[nodiscard]] std::string render_metrics(const MetricsSnapshot& snapshot);

}  // namespace hbeam::daemon::prometheus
