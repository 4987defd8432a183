#pragma once
/// @file hbeamd as a Sparkplug B edge node. The control loop's thread only copies a fixed-size sample
/// into a latest-value slot (offer(), a lock held for the copy alone); everything else runs on the MQTT
/// client's own thread: the births, data by exception, the will, rebirth, reconnects, and the reading
/// of commands, which go to the cell's thread through the same control protocol as the status port's.
/// Nothing of the production record depends on the broker.

#include <atomic>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <unordered_map>

#include "hbeam/daemon/daemon_config.hpp"
#include "hbeam/mqtt/client.hpp"
#include "hbeam/sparkplug/cell_metrics.hpp"
#include "hbeam/sparkplug/edge_node.hpp"

namespace hbeam::daemon {

class Cell;

/// Copies the cell's state into a sample: no JSON built, nothing allocated but the controller's name
/// (latency quantiles are the caller's, computed at most once a second).
void fill_cell_sample(const Cell& cell, sparkplug::CellSample& sample);

/// A command from the plant as the status port's control request (the same parser, checks and log),
/// or an error reply naming what is wrong with it. origin names it in the log.
[[nodiscard]] nlohmann::json plant_command_request(const sparkplug::CellCommand& command, std::string& error);

/// Where the edge node keeps its last bdSeq across restarts: "<db>.bdseq" beside the production record;
/// empty (not kept) for a record in memory.
[[nodiscard]] std::string bd_seq_file_for(const std::string& db);

/// A bdSeq read back from its file.
struct StoredBdSeq {
  std::optional<std::uint8_t> last;  ///< the last session's bdSeq, when the file held one
  std::string error;                 ///< why not, empty when the file is simply not there (a first start)
};
/// Reads the file bd_seq_file_for() names: one decimal 0..255 and a newline; anything else is an error.
[[nodiscard]] StoredBdSeq load_bd_seq(const std::string& path);
/// Writes bd_seq to path atomically (a temporary beside it, fsync, rename, fsync of the folder), so a
/// crash leaves the old value or the new one; the error naming what failed, empty on success.
[[nodiscard]] std::string save_bd_seq(const std::string& path, std::uint64_t bd_seq);

/// The edge node.
class MqttEdgeNode {
 public:
  /// Runs a command on the cell's thread and answers with its control reply object
  /// ({"ok": true, "result": ...} or {"ok": false, "error": ...}), once, from any thread.
  using Reply = std::function<void(nlohmann::json reply)>;
  /// Hands a command to the cell's thread; called on the MQTT thread.
  using CommandRunner =
      std::function<void(const sparkplug::CellCommand& command, const std::string& origin, Reply reply)>;

  /// An edge node for config (enabled), with credentials when given, keeping its bdSeq in bd_seq_file
  /// (bd_seq_file_for(); empty: not kept, every process starts at 0). A missing, unreadable or corrupt
  /// file is logged and the node starts at bdSeq 0; nothing of it stops the daemon. Nothing connects
  /// before start().
  MqttEdgeNode(const MqttConfig& config, const MqttCredentials& credentials, CommandRunner runner,
               std::string bd_seq_file = {});
  ~MqttEdgeNode();
  MqttEdgeNode(const MqttEdgeNode&) = delete;
  MqttEdgeNode& operator=(const MqttEdgeNode&) = delete;

  /// Starts the client's thread.
  void start();
  /// Publishes NDEATH, disconnects (within a second) and joins the thread.
  void stop();
  /// The cell's newest sample; from any thread, never blocks on I/O.
  void offer(const sparkplug::CellSample& sample) noexcept;

  /// Counters for status and /metrics: connected, connects, connect_failures, disconnects, published,
  /// dropped, received, births, bd_seq, bd_seq_save_failures, commands, commands_refused (device
  /// commands_refused among them), commands_duplicate, device_rebirths.
  [[nodiscard]] nlohmann::json metrics() const;

 private:
  struct Outcome {
    bool done = false;       // the reply is in (else: running)
    bool ok = false;
    std::string result;      // "ok" or the error
    std::string reply;       // the reply's result as JSON text
  };
  struct Answer {
    std::string id;
    Outcome outcome;
  };

  void keep_bd_seq();
  void on_device_command(const sparkplug::ReceivedCommand& received);
  void on_connected();
  void on_message(const mqtt::Message& m);
  void on_wake();
  void publish_all(std::vector<sparkplug::OutMessage> messages);
  void publish_birth();
  void answer(const std::string& id, const Outcome& outcome);
  void refuse(const std::string& id, const std::string& why, const std::string& what);
  void remember(const std::string& id, Outcome outcome);

  MqttConfig config_;
  CommandRunner runner_;
  std::string origin_;
  std::string bd_seq_file_;
  // MQTT thread only.
  sparkplug::EdgeNode node_;
  sparkplug::NodeValues values_;
  sparkplug::CellSample taken_;  // the slot's copy, read outside the lock
  bool have_sample_ = false;
  bool birth_due_ = false;
  std::string bd_seq_save_error_;  // the last failure to keep bdSeq, logged once until it changes
  std::chrono::steady_clock::time_point started_ = std::chrono::steady_clock::now();
  std::chrono::steady_clock::time_point heartbeat_at_{};  // the last Node/Uptime s sent
  std::unordered_map<std::string, Outcome> commands_;  // by id: idempotency
  std::deque<std::string> command_order_;              // oldest first, bounded
  // Handed over between threads.
  std::mutex slot_mutex_;
  sparkplug::CellSample slot_;
  bool slot_fresh_ = false;
  std::mutex answers_mutex_;
  std::deque<Answer> answers_;
  std::atomic<std::uint64_t> births_{0};
  std::atomic<std::uint64_t> commands_received_{0};
  std::atomic<std::uint64_t> commands_refused_{0};
  std::atomic<std::uint64_t> commands_duplicate_{0};
  std::atomic<std::uint64_t> bd_seq_{0};
  std::atomic<std::uint64_t> bd_seq_save_failures_{0};
  std::atomic<std::uint64_t> device_commands_refused_{0};
  std::atomic<std::uint64_t> device_rebirths_{0};
  std::unique_ptr<mqtt::Client> client_;  // last: its thread uses everything above
};

}  // namespace hbeam::daemon
