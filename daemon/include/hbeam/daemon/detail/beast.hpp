#pragma once
// The Boost.Beast headers the daemon's web server uses, included in one place.
//
// Same reason as station/detail/asio.hpp: GCC 12 at -O2/-O3 reports -Wnull-dereference false positives
// inside Asio/Beast code once inlined, attributed to the header lines. Silencing the warning for exactly
// these headers' lines keeps it active for ours. Include "hbeam/station/detail/asio.hpp" first.

#include "hbeam/station/detail/asio.hpp"

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wnull-dereference"
#endif

#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif
