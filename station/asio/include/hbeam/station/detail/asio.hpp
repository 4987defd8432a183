#pragma once
// The Asio headers the station module uses, included in one place.
//
// GCC 12 at -O2/-O3 reports -Wnull-dereference false positives inside Asio's own code once it is
// inlined (io_context executor comparison, scheduler::compensating_work_started, and libstdc++'s
// shared_ptr::get under Asio's handler allocators). GCC attributes those warnings to the header
// lines, so silencing the warning for exactly these headers' lines keeps it active for ours.
// <memory> is included inside the region for the same reason (its first inclusion fixes the lines).

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wnull-dereference"
#endif

#include <boost/asio/any_io_executor.hpp>
#include <boost/asio/dispatch.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/read.hpp>
#include <boost/asio/read_until.hpp>
#include <boost/asio/signal_set.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/asio/streambuf.hpp>
#include <boost/asio/write.hpp>
#include <memory>

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif
