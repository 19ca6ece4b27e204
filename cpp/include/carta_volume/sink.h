// SPDX-License-Identifier: GPL-3.0-or-later
// The interface through which the carta-volume plugin's replies leave: a host implements it once
// per connection and hands it to Plugin::OpenSession.

#ifndef CARTA_VOLUME_SINK_H_
#define CARTA_VOLUME_SINK_H_

#include <cstdint>

#include "rust/cxx.h"

namespace carta_volume {

class Sink {
public:
    virtual ~Sink() = default;

    // Called from the plugin's worker threads, several at once, and after the host's socket has
    // closed: copy the bytes, hand them to the event loop (uWS::Loop::defer) and return. Once
    // the frame is written the host reports it with Session::OnSent. An exception thrown here
    // is logged by the plugin and the message is lost; it never unwinds into Rust.
    virtual void Send(rust::Slice<const uint8_t> bytes, bool binary, bool compress) const = 0;
};

// Where the plugin's log goes when a host routes it into its own logger (CARTA: spdlog), set
// with SetLogSink. Level: 0 error, 1 warn, 2 info, 3 debug, 4 trace. Target: the plugin's module
// (e.g. "protocol::service"). Called from any of the plugin's threads, several at once; must
// not block for long. An exception thrown here is swallowed.
class LogSink {
public:
    virtual ~LogSink() = default;
    virtual void Log(uint8_t level, rust::Str target, rust::Str message) const = 0;
};

} // namespace carta_volume

#endif // CARTA_VOLUME_SINK_H_
