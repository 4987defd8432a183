#include "hbeam/daemon/line_framer.hpp"

#include <gtest/gtest.h>

#include <string>
#include <vector>

namespace hbeam::daemon {
namespace {

using R = LineFramer::Result;

// Feeds chunks and collects what the framer reports: lines as they are, "<too long>" for refusals.
std::vector<std::string> frame(LineFramer& f, const std::vector<std::string>& chunks) {
  std::vector<std::string> out;
  for (const std::string& c : chunks) {
    std::string_view data(c);
    for (;;) {
      const R r = f.next(data);
      if (r == R::kNeedMore) break;
      out.push_back(r == R::kLine ? f.line() : "<too long>");
    }
    EXPECT_TRUE(data.empty());
  }
  return out;
}

TEST(LineFramer, SplitsLinesAcrossChunksAndDropsCarriageReturns) {
  LineFramer f(64);
  EXPECT_EQ(frame(f, {"{\"cmd\":", "\"status\"}\r\n{\"a\":1}\n\n", "tail"}),
            (std::vector<std::string>{"{\"cmd\":\"status\"}", "{\"a\":1}", ""}));
  EXPECT_EQ(frame(f, {"\n"}), (std::vector<std::string>{"tail"}));
}

TEST(LineFramer, ALineOverTheLimitIsReportedOnceAtItsEndAndTheNextLineIsFine) {
  LineFramer f(8);
  EXPECT_EQ(frame(f, {"12345678\n"}), (std::vector<std::string>{"12345678"}));  // exactly the limit
  EXPECT_EQ(frame(f, {"123456789", std::string(100000, 'x'), "\nok\n"}),
            (std::vector<std::string>{"<too long>", "ok"}));
  EXPECT_EQ(frame(f, {"12345", "6789\n"}), (std::vector<std::string>{"<too long>"}));
}

TEST(LineFramer, NeedMoreOnEmptyInput) {
  LineFramer f(8);
  std::string_view empty;
  EXPECT_EQ(f.next(empty), R::kNeedMore);
}

}  // namespace
}  // namespace hbeam::daemon
