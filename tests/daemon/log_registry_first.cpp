// spdlog's registry is a function-local static inside Debian's shared libspdlog. The tests start
// station threads that log before the main thread does. ThreadSanitizer does not instrument that
// library and misses the guard that orders the registry's construction, so every later log call on
// the main thread looks like a race. Building the registry here, at load time on the main thread and
// before any thread exists, orders it by thread creation, which TSan sees. hbeamd's main() sets up
// logging before it starts a thread, so it needs nothing like this.

#include <spdlog/spdlog.h>

namespace {

[[maybe_unused]] const spdlog::logger* const kRegistryFirst = spdlog::default_logger_raw();

}  // namespace
