#include "hbeam/daemon/wal_syncer.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <utility>

namespace hbeam::daemon {

WalSyncer::WalSyncer(std::string path) : path_(std::move(path)), thread_([this] { run(); }) {}

WalSyncer::~WalSyncer() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  wake_.notify_one();
  thread_.join();
}

void WalSyncer::set_on_durable(Durable on_durable) {
  std::lock_guard lock(mutex_);
  on_durable_ = std::move(on_durable);
}

void WalSyncer::request(std::uint64_t seq) noexcept {
  {
    std::lock_guard lock(mutex_);
    if (seq <= requested_) return;
    requested_ = seq;
  }
  wake_.notify_one();
}

std::uint64_t WalSyncer::synced() const noexcept {
  std::lock_guard lock(mutex_);
  return synced_;
}

std::uint64_t WalSyncer::failures() const noexcept {
  std::lock_guard lock(mutex_);
  return failures_;
}

std::error_code WalSyncer::sync_once() {
  if (fd_.get() < 0) {
    // fdatasync flushes the file, whichever descriptor names it: SQLite's own stays SQLite's.
    fd_.reset(::open(path_.c_str(), O_RDONLY | O_CLOEXEC | O_NOFOLLOW));
    if (fd_.get() < 0) return {errno, std::generic_category()};
  }
  if (::fdatasync(fd_.get()) != 0) return {errno, std::generic_category()};
  return {};
}

void WalSyncer::run() {
  std::unique_lock lock(mutex_);
  for (;;) {
    wake_.wait(lock, [this] { return stopping_ || requested_ > synced_; });
    if (requested_ <= synced_) return;  // stopping, nothing left to sync
    const std::uint64_t target = requested_;
    lock.unlock();
    const std::error_code ec = sync_once();
    lock.lock();
    if (ec) {
      ++failures_;
    } else {
      synced_ = target;
    }
    const Durable tell = on_durable_;
    lock.unlock();
    if (tell) tell(target, ec);
    lock.lock();
    // A failed sync is told once; the next commit asks again.
    if (ec && requested_ == target) requested_ = synced_;
  }
}

}  // namespace hbeam::daemon
