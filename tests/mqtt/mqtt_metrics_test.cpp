// The edge node's counters on /metrics.
#include <gtest/gtest.h>

#include "hbeam/daemon/prometheus.hpp"

namespace hbeam::daemon::prometheus {
namespace {

TEST(MqttMetrics, TheEdgeNodesCountersAreOnTheMetricsPage) {
  MetricsSnapshot s;
  s.mqtt = {{"connected", true}, {"connects", 2},  {"connect_failures", 3}, {"disconnects", 1},
            {"published", 400},  {"dropped", 7},   {"received", 5},         {"births", 3},
            {"bd_seq", 4},       {"commands", 5},  {"commands_refused", 2}, {"commands_duplicate", 1},
            {"device_commands_refused", 6}, {"device_rebirths", 8}, {"bd_seq_save_failures", 9}};
  const std::string text = render_metrics(s);
  for (const char* line : {"hbeam_mqtt_connected 1", "hbeam_mqtt_connects_total 2", "hbeam_mqtt_connect_failures_total 3",
                           "hbeam_mqtt_disconnects_total 1", "hbeam_mqtt_published_total 400", "hbeam_mqtt_dropped_total 7",
                           "hbeam_mqtt_births_total 3", "hbeam_mqtt_commands_total 5", "hbeam_mqtt_commands_refused_total 2",
                           "hbeam_mqtt_commands_duplicate_total 1", "hbeam_mqtt_device_commands_refused_total 6",
                           "hbeam_mqtt_device_rebirths_total 8", "hbeam_mqtt_bd_seq_save_failures_total 9"})
    EXPECT_NE(text.find(std::string("\n") + line + "\n"), std::string::npos) << line << "\n" << text;
  // Off: no family at all.
  EXPECT_EQ(render_metrics(MetricsSnapshot{}).find("hbeam_mqtt"), std::string::npos);
}

}  // namespace
}  // namespace hbeam::daemon::prometheus
