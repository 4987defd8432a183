#pragma once
/// @file A Sparkplug B edge node with devices, as a state machine without I/O: it makes the will (NDEATH
/// with the session's bdSeq), the births, the data by exception (deadbands, a rate cap), the deaths,
/// and reads commands addressed to it. Its owner moves the bytes to and from the broker.

#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "hbeam/sparkplug/payload.hpp"
#include "hbeam/sparkplug/topic.hpp"

namespace hbeam::sparkplug {

/// The name of the birth/death sequence metric.
inline constexpr std::string_view kBdSeqMetric = "bdSeq";
/// The name of the rebirth request metric.
inline constexpr std::string_view kRebirthMetric = "Node Control/Rebirth";
/// The name of a device's rebirth request metric (in its DBIRTH; a DCMD setting it true asks for that
/// device's DBIRTH again).
inline constexpr std::string_view kDeviceRebirthMetric = "Device Control/Rebirth";

/// Sparkplug's message sequence: 0 at NBIRTH, then +1 mod 256 on every message of the node.
class SeqCounter {
 public:
  /// The next number (0 after reset), then advances.
  [[nodiscard]] std::uint64_t take() noexcept {
    const std::uint64_t v = next_;
    next_ = static_cast<std::uint8_t>(next_ + 1);
    return v;
  }
  /// The next number to be taken.
  [[nodiscard]] std::uint64_t peek() const noexcept { return next_; }
  /// Back to 0 (at NBIRTH).
  void reset() noexcept { next_ = 0; }

 private:
  std::uint8_t next_ = 0;
};

/// One metric's definition.
struct MetricDef {
  std::string name;                    ///< its Sparkplug name ("Job/Plates Done")
  DataType type = DataType::kDouble;   ///< its data type
  double deadband = 0.0;               ///< numeric: a change of at most this is not reported
  bool urgent = false;                 ///< a change is reported at once, not held by the rate cap
};

/// One device and its metrics (Device Control/Rebirth is added by EdgeNode).
struct DeviceDef {
  std::string id;                 ///< device id (topic part)
  std::vector<MetricDef> metrics; ///< its metrics
};

/// The node's metrics (bdSeq and Node Control/Rebirth are added by EdgeNode) and its devices.
struct NodeSchema {
  std::vector<MetricDef> node;      ///< node metrics
  std::vector<DeviceDef> devices;   ///< devices
};

/// Current values, indexed like the schema.
struct NodeValues {
  std::vector<MetricValue> node;                 ///< one per node metric
  std::vector<std::vector<MetricValue>> devices; ///< one vector per device, one value per metric
  std::vector<bool> device_online;               ///< one per device: offline devices get DDEATH
};

/// How data is reported.
struct ReportPolicy {
  /// At most one DATA message per topic this often, except for urgent changes (wall time).
  std::chrono::milliseconds min_interval{100};
};

/// One MQTT message to publish.
struct OutMessage {
  std::string topic;    ///< topic
  std::string payload;  ///< encoded Sparkplug B payload
  int qos = 0;          ///< MQTT QoS
  bool retain = false;  ///< retain flag
};

/// What a command message asked for, after the node's own metrics (rebirth) were taken out.
struct ReceivedCommand {
  bool rebirth = false;          ///< Node Control/Rebirth = true (NCMD), Device Control/Rebirth = true (DCMD)
  std::vector<Metric> metrics;   ///< the other metrics, with names resolved from aliases
  std::string device;            ///< the device of a DCMD, empty for NCMD
};

/// An edge node. Metric aliases are fixed at construction (1, 2, ... over the node's metrics, then each
/// device's, then each device's Device Control/Rebirth), unique across the node and its devices as the
/// specification asks.
class EdgeNode {
 public:
  /// Throws std::invalid_argument on a bad id, a duplicate name or a schema with no metrics.
  EdgeNode(std::string group, std::string node, NodeSchema schema, ReportPolicy policy = {});

  /// A new MQTT session: takes the next bdSeq (0 for the first, unless set_next_bd_seq() said otherwise;
  /// then +1 mod 256 each session) and returns the NDEATH to register as its will (QoS 1, not
  /// retained). The node is unborn until birth().
  [[nodiscard]] OutMessage begin_session();
  /// The bdSeq the next begin_session() takes (mod 256): the previous process's last one + 1, so that a
  /// host tells this process's sessions from the last one's across a restart.
  void set_next_bd_seq(std::uint64_t next) noexcept { next_bd_seq_ = static_cast<std::uint8_t>(next); }
  /// NBIRTH (seq 0, bdSeq, Rebirth = false, every node metric with name, alias and type), then a DBIRTH
  /// for each online device. Also what a rebirth request is answered with (same bdSeq).
  [[nodiscard]] std::vector<OutMessage> birth(const NodeValues& values, std::uint64_t timestamp_ms);
  /// What changed since last reported: NDATA and DDATA (aliases only), DDEATH for a device gone
  /// offline, DBIRTH for one back. Empty before birth. now is the rate cap's clock.
  [[nodiscard]] std::vector<OutMessage> report(const NodeValues& values, std::uint64_t timestamp_ms,
                                               std::chrono::steady_clock::time_point now);
  /// The DBIRTH of the device with this id again (a Device Control/Rebirth), with its current values;
  /// nullopt before birth, for an unknown device or one offline (its DDEATH stands).
  [[nodiscard]] std::optional<OutMessage> rebirth_device(const NodeValues& values, std::string_view device,
                                                         std::uint64_t timestamp_ms);
  /// An NDATA with just these node metrics (by index), now, whatever the deadbands and the rate cap
  /// (a command's result). values holds them. nullopt before birth.
  [[nodiscard]] std::optional<OutMessage> report_now(const NodeValues& values, const std::vector<std::size_t>& which,
                                                     std::uint64_t timestamp_ms);
  /// The NDEATH of the current session (published before a clean disconnect; the will otherwise).
  [[nodiscard]] OutMessage death() const;
  /// Marks the node unborn (the session ended); the next birth() publishes everything again.
  void session_lost() noexcept { born_ = false; }

  /// Reads an NCMD or DCMD payload for this node; nullopt with error set when topic or payload is not
  /// a command to it (or a metric names no known alias).
  [[nodiscard]] std::optional<ReceivedCommand> read_command(std::string_view topic, std::string_view payload,
                                                            std::string& error) const;

  /// The topics to subscribe to for commands: NCMD/<node> and DCMD/<node>/+.
  [[nodiscard]] std::vector<std::string> command_topics() const;
  /// The current session's bdSeq (0-255).
  [[nodiscard]] std::uint64_t bd_seq() const noexcept { return bd_seq_; }
  /// The seq the next message takes.
  [[nodiscard]] std::uint64_t next_seq() const noexcept { return seq_.peek(); }
  /// Whether NBIRTH went out in this session.
  [[nodiscard]] bool born() const noexcept { return born_; }
  /// The alias of a node metric (by index into schema().node).
  [[nodiscard]] std::uint64_t node_alias(std::size_t index) const noexcept { return node_alias0_ + index; }
  /// The alias of a device metric.
  [[nodiscard]] std::uint64_t device_alias(std::size_t device, std::size_t index) const noexcept {
    return device_alias0_[device] + index;
  }
  /// The alias of a device's Device Control/Rebirth.
  [[nodiscard]] std::uint64_t device_rebirth_alias(std::size_t device) const noexcept {
    return device_rebirth_alias0_ + device;
  }
  /// The schema.
  [[nodiscard]] const NodeSchema& schema() const noexcept { return schema_; }
  /// The group id.
  [[nodiscard]] const std::string& group() const noexcept { return group_; }
  /// The edge node id.
  [[nodiscard]] const std::string& node() const noexcept { return node_; }

 private:
  struct TopicState {
    std::vector<MetricValue> last;  // as last reported
    std::chrono::steady_clock::time_point last_sent{};
  };
  [[nodiscard]] OutMessage make(MessageType type, std::string_view device, Payload payload, int qos = 0);
  [[nodiscard]] OutMessage device_birth(std::size_t d, const std::vector<MetricValue>& values, std::uint64_t ts);
  [[nodiscard]] std::optional<Payload> changes(const std::vector<MetricDef>& defs, std::uint64_t alias0,
                                               const std::vector<MetricValue>& values, TopicState& state,
                                               std::uint64_t ts, std::chrono::steady_clock::time_point now);
  void check_values(const NodeValues& values) const;

  std::string group_;
  std::string node_;
  NodeSchema schema_;
  ReportPolicy policy_;
  std::uint64_t rebirth_alias_ = 0;
  std::uint64_t node_alias0_ = 0;
  std::vector<std::uint64_t> device_alias0_;
  std::uint64_t device_rebirth_alias0_ = 0;  // device d's Device Control/Rebirth: this + d
  std::uint64_t bd_seq_ = 0;
  std::uint8_t next_bd_seq_ = 0;
  bool session_started_ = false;
  bool born_ = false;
  SeqCounter seq_;
  TopicState node_state_;
  std::vector<TopicState> device_state_;
  std::vector<bool> device_born_;
};

/// True when a differs from b by more than the deadband (numbers) or at all (others, null).
[[nodiscard]] bool changed(const MetricValue& a, const MetricValue& b, double deadband) noexcept;

}  // namespace hbeam::sparkplug
