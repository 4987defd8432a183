#include "hbeam/daemon/server_guard.hpp"

#include <system_error>

#include <spdlog/spdlog.h>

#include <cerrno>

namespace hbeam::daemon {

namespace asio = boost::asio;
using asio::ip::tcp;
using nlohmann::json;

struct AcceptLoop::State : std::enable_shared_from_this<AcceptLoop::State> {
  State(asio::io_context& io, const tcp::endpoint& ep, std::chrono::milliseconds b)
      : acceptor(io, ep), timer(io), backoff(b) {}
  void accept();
  tcp::acceptor acceptor;
  asio::steady_timer timer;
  std::chrono::milliseconds backoff;
  Handler handler;
  std::uint64_t backoffs = 0;
  bool stopped = false;
};

bool is_resource_exhaustion(const boost::system::error_code& ec) noexcept {
  if (ec.category() != boost::system::system_category()) return false;
  const int v = ec.value();
  return v == EMFILE || v == ENFILE || v == ENOBUFS || v == ENOMEM;
}

namespace {

const char* exhaustion_name(int v) noexcept {
  switch (v) {
    case EMFILE: return "out of file descriptors for this process";
    case ENFILE: return "out of file descriptors for the system";
    case ENOBUFS: return "out of socket buffers";
    case ENOMEM: return "out of memory";
    default: return "out of resources";
  }
}

}  // namespace

void AcceptLoop::State::accept() {
  acceptor.async_accept([self = shared_from_this()](const boost::system::error_code& ec, tcp::socket socket) {
    if (self->stopped || ec == asio::error::operation_aborted) return;
    if (!ec) {
      if (self->handler) self->handler(std::move(socket));
      return self->accept();
    }
    if (!is_resource_exhaustion(ec)) return self->accept();  // that connection is gone; the next may work
    // Out of descriptors: the pending connection stays in the backlog; try again after a pause.
    // Named without an error_category call: out of descriptors, UBSan's check of that virtual call
    // cannot read the process's maps and reports an invalid vptr (the ASan build's CI failure).
    if (self->backoffs++ % 100 == 0)
      spdlog::warn("accept: {} (errno {}); backing off {} ms", exhaustion_name(ec.value()), ec.value(),
                   self->backoff.count());
    self->timer.expires_after(self->backoff);
    self->timer.async_wait([self](const boost::system::error_code& tec) {
      if (tec || self->stopped) return;
      self->accept();
    });
  });
}

AcceptLoop::AcceptLoop(asio::io_context& io, const tcp::endpoint& endpoint, std::chrono::milliseconds backoff)
    : state_(std::make_shared<State>(io, endpoint, backoff)) {}

AcceptLoop::~AcceptLoop() { stop(); }

void AcceptLoop::start(Handler handler) {
  state_->handler = std::move(handler);
  state_->accept();
}

void AcceptLoop::stop() {
  if (state_->stopped) return;
  state_->stopped = true;
  state_->handler = nullptr;
  boost::system::error_code ignored;
  state_->acceptor.close(ignored);
  state_->timer.cancel();
}

tcp::endpoint AcceptLoop::local_endpoint() const {
  boost::system::error_code ec;
  return state_->acceptor.local_endpoint(ec);
}

std::uint64_t AcceptLoop::backoffs() const noexcept { return state_->backoffs; }

bool is_loopback_peer(const asio::ip::address& a) noexcept {
  if (a.is_v6() && a.to_v6().is_v4_mapped())
    return asio::ip::make_address_v4(asio::ip::v4_mapped, a.to_v6()).is_loopback();
  return a.is_loopback();
}

Lane choose_lane(const ConnectionLimits& limits, std::size_t open, std::size_t open_from_peer,
                 const asio::ip::address& peer) noexcept {
  if (open >= limits.max_clients) return Lane::kReserve;
  if (limits.max_per_peer > 0 && !is_loopback_peer(peer) && open_from_peer >= limits.max_per_peer)
    return Lane::kReserve;
  return Lane::kNormal;
}

void PeerCounts::remove(const asio::ip::address& a) {
  const auto it = counts_.find(a);
  if (it == counts_.end()) return;
  if (--it->second == 0) counts_.erase(it);
}

std::size_t PeerCounts::count(const asio::ip::address& a) const {
  const auto it = counts_.find(a);
  return it == counts_.end() ? 0 : it->second;
}

std::uint64_t ReservePool::add(Closer close) {
  while (entries_.size() >= capacity_) {
    auto oldest = std::move(entries_.front().second);
    entries_.pop_front();
    ++evicted_;
    if (oldest) oldest();
  }
  const std::uint64_t id = ++next_id_;
  entries_.emplace_back(id, std::move(close));
  return id;
}

void ReservePool::remove(std::uint64_t id) {
  for (auto it = entries_.begin(); it != entries_.end(); ++it) {
    if (it->first == id) {
      entries_.erase(it);
      return;
    }
  }
}

void ReservePool::close_all() {
  auto entries = std::move(entries_);
  entries_.clear();
  for (auto& [id, close] : entries)
    if (close) close();
}

bool is_valid_utf8(std::string_view s) noexcept {
  std::size_t i = 0;
  while (i < s.size()) {
    const auto c = static_cast<unsigned char>(s[i]);
    std::size_t len = 0;
    std::uint32_t cp = 0;
    if (c < 0x80) {
      ++i;
      continue;
    }
    if ((c & 0xE0U) == 0xC0U) {
      len = 2;
      cp = c & 0x1FU;
    } else if ((c & 0xF0U) == 0xE0U) {
      len = 3;
      cp = c & 0x0FU;
    } else if ((c & 0xF8U) == 0xF0U) {
      len = 4;
      cp = c & 0x07U;
    } else {
      return false;
    }
    if (i + len > s.size()) return false;
    for (std::size_t k = 1; k < len; ++k) {
      const auto cc = static_cast<unsigned char>(s[i + k]);
      if ((cc & 0xC0U) != 0x80U) return false;
      cp = (cp << 6U) | (cc & 0x3FU);
    }
    // Overlong forms, surrogates and values past U+10FFFF are invalid too.
    if ((len == 2 && cp < 0x80) || (len == 3 && cp < 0x800) || (len == 4 && cp < 0x10000) || cp > 0x10FFFF ||
        (cp >= 0xD800 && cp <= 0xDFFF))
      return false;
    i += len;
  }
  return true;
}

std::string repair_utf8(std::string_view s) {
  std::string out;
  out.reserve(s.size());
  std::size_t i = 0;
  while (i < s.size()) {
    const auto c = static_cast<unsigned char>(s[i]);
    std::size_t len = 1;
    if (c >= 0xC0U && c < 0xE0U) len = 2;
    else if (c >= 0xE0U && c < 0xF0U) len = 3;
    else if (c >= 0xF0U && c < 0xF8U) len = 4;
    if (c < 0x80U || (len > 1 && i + len <= s.size() && is_valid_utf8(s.substr(i, len)))) {
      out.append(s.substr(i, len));
      i += len;
    } else {
      out.push_back('?');
      ++i;
    }
  }
  return out;
}

StopReason sanitize_stop_reason(const json* reason) {
  if (reason == nullptr) return {"(no reason given)", ""};
  if (reason->is_null()) return {"(no reason given)", "reason was null"};
  if (!reason->is_string())
    return {std::string("(invalid reason: ") + reason->type_name() + ")",
            std::string("reason was a ") + reason->type_name() + ", not a string"};
  std::string text = reason->get<std::string>();  // valid UTF-8: the parser checked it
  StopReason out;
  if (text.size() > kMaxStopReason) {
    std::size_t cut = kMaxStopReason;
    while (cut > 0 && (static_cast<unsigned char>(text[cut]) & 0xC0U) == 0x80U) --cut;  // not mid-character
    out.problem = "reason of " + std::to_string(text.size()) + " bytes cut to " + std::to_string(cut);
    text.resize(cut);
    text += "...";
  }
  bool controls = false;
  for (auto& ch : text) {
    const auto u = static_cast<unsigned char>(ch);
    if (u < 0x20U || u == 0x7FU) {
      ch = ' ';
      controls = true;
    }
  }
  if (controls) out.problem += std::string(out.problem.empty() ? "" : "; ") + "control characters replaced";
  const bool blank = text.find_first_not_of(' ') == std::string::npos;
  if (blank) {
    out.text = "(no reason given)";
    out.problem = text.empty() ? "reason was empty" : "reason was blank";
    return out;
  }
  out.text = std::move(text);
  return out;
}

}  // namespace hbeam::daemon
