#include "hbeam/daemon/line_framer.hpp"

namespace hbeam::daemon {

LineFramer::Result LineFramer::next(std::string_view& data) {
  if (complete_) {
    line_.clear();
    complete_ = false;
  }
  while (!data.empty()) {
    const std::size_t nl = data.find('\n');
    const std::string_view part = data.substr(0, nl);
    if (!discarding_) {
      if (line_.size() + part.size() > max_line_) {
        discarding_ = true;
        line_.clear();
        line_.shrink_to_fit();  // a near-limit line must not keep its memory per client
      } else {
        line_.append(part);
      }
    }
    if (nl == std::string_view::npos) {
      data = {};
      return Result::kNeedMore;
    }
    data.remove_prefix(nl + 1);
    complete_ = true;
    if (discarding_) {
      discarding_ = false;
      return Result::kTooLong;
    }
    if (!line_.empty() && line_.back() == '\r') line_.pop_back();
    return line_.find('\0') == std::string::npos ? Result::kLine : Result::kNulByte;
  }
  return Result::kNeedMore;
}

}  // namespace hbeam::daemon
