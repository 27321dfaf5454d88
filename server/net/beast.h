// Boost.Beast/Asio includes and short names for the network layer's .cc
// files only (never include it from a widely used header: it is slow).
#pragma once

// Every target that compiles Asio code defines this (CMake): one binary may
// link the agent and the server, and Asio's inline code differs without it.
#ifndef BOOST_ASIO_NO_DEPRECATED
#error "BOOST_ASIO_NO_DEPRECATED must be defined for every Asio user (see pi-agent/CMakeLists.txt)"
#endif

#include <boost/asio/dispatch.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>

#include "server/net/http_types.h"

namespace station::server::net {

namespace beast = boost::beast;
namespace http = boost::beast::http;
namespace websocket = boost::beast::websocket;
namespace asio = boost::asio;
using tcp = boost::asio::ip::tcp;

using BeastRequest = http::request<http::string_body>;

// Copies a Beast request into the plain value the routes take. False when the
// target is malformed.
bool ToHttpRequest(const BeastRequest& in, HttpRequest* out);

}  // namespace station::server::net
