#include "hbeam/daemon/latency_ring.hpp"

#include <algorithm>
#include <stdexcept>

namespace hbeam::daemon {

LatencyRing::LatencyRing(std::size_t capacity) : capacity_(capacity) {
  if (capacity == 0) throw std::invalid_argument("LatencyRing: capacity must be > 0");
  values_.reserve(capacity);
}

void LatencyRing::add(std::uint32_t us) noexcept {
  if (values_.size() < capacity_) {
    values_.push_back(us);  // within the reserved capacity: no allocation
    return;
  }
  values_[next_] = us;
  next_ = (next_ + 1) % capacity_;
}

LatencyRing::Summary LatencyRing::summary() const {
  if (values_.empty()) return {};
  std::vector<std::uint32_t> v = values_;
  std::sort(v.begin(), v.end());
  auto at = [&](double q) { return v[static_cast<std::size_t>(q * static_cast<double>(v.size() - 1))]; };
  return {v.size(), at(0.5), at(0.99), v.back()};
}

}  // namespace hbeam::daemon
