// The seam a CARTA-like SessionManager adds to serve carta-volume beside its own protocol: the
// lines below are what changes in SessionManager's OnConnect, OnMessage, OnDrain and
// OnDisconnect. CARTA's messages are binary protobuf frames; the plugin's requests are JSON text
// frames, so a text frame other than CARTA's "PING" belongs to the plugin and every binary frame
// stays CARTA's. The plugin's replies are JSON text frames and binary frames that start with
// "CVOL" (docs/protocol.md), which a frontend tells apart from CARTA's by those four bytes.
//
// carta-shaped-host (cpp/examples/carta_shaped_host.cc) runs this seam inside a host that
// behaves like CARTA's backend, and CTest certifies it with the conformance suite;
// docs/integrating-with-carta.md walks through it.

#ifndef CARTA_VOLUME_EXAMPLES_VOLUME_SEAM_H_
#define CARTA_VOLUME_EXAMPLES_VOLUME_SEAM_H_

#include <cstdint>
#include <cstdio>
#include <exception>
#include <memory>
#include <string>
#include <string_view>
#include <unordered_map>

#include <App.h>

#include "carta_volume/plugin.h"

namespace example {

// CARTA's per-socket data.
struct PerSocketData {
    uint32_t session_id;
    std::string address;
};
using WSType = uWS::WebSocket<false, true, PerSocketData>;

class VolumeSeam {
    // Every call into the plugin from a uWS callback goes through this: an exception (a
    // `rust::Error`, which the plugin throws only for a host-side fault such as a socket it no
    // longer knows) must not unwind through uSockets' C frames, which would terminate the
    // backend. CARTA would log with spdlog::error instead of stderr.
    template <typename Call>
    static void Guarded(const char* what, Call&& call) {
        try {
            call();
        } catch (const std::exception& error) {
            std::fprintf(stderr, "carta-volume: %s failed: %s\n", what, error.what());
        }
    }

public:
    // At SessionManager's construction, on the loop thread.
    VolumeSeam(uWS::Loop* loop, const carta_volume::PluginConfig& config) : _loop(loop), _plugin(carta_volume::NewPlugin(config)) {}

    // SessionManager::OnConnect, after the CARTA session exists.
    void OnConnect(WSType* ws) {
        uint32_t session_id = ws->getUserData()->session_id;
        _sockets[session_id] = ws;
        Guarded("OpenSession", [&] {
            _sessions.emplace(session_id, _plugin->OpenSession(std::make_shared<Sink>(this, session_id)));
        });
    }

    // At the top of SessionManager::OnMessage: true when the frame was the plugin's.
    bool Claim(WSType* ws, std::string_view message, uWS::OpCode op_code) {
        if (op_code != uWS::OpCode::TEXT || message == "PING") {
            return false;
        }
        auto session = _sessions.find(ws->getUserData()->session_id);
        if (session == _sessions.end()) {
            return false;
        }
        Guarded("OnMessage", [&] {
            session->second->OnMessage(
                rust::Slice<const uint8_t>(reinterpret_cast<const uint8_t*>(message.data()), message.size()), false);
        });
        return true;
    }

    // SessionManager::OnDrain.
    void OnDrain(WSType* ws) {
        auto session = _sessions.find(ws->getUserData()->session_id);
        if (session != _sessions.end()) {
            Guarded("OnDrain", [&] { session->second->OnDrain(ws->getBufferedAmount()); });
        }
    }

    // SessionManager::OnDisconnect.
    void OnDisconnect(WSType* ws) {
        uint32_t session_id = ws->getUserData()->session_id;
        _sockets.erase(session_id);
        auto session = _sessions.find(session_id);
        if (session != _sessions.end()) {
            Guarded("Close", [&] { session->second->Close(); });
            _sessions.erase(session);
        }
    }

private:
    // Replies arrive on the plugin's threads and are written on the loop, as CARTA's own
    // worker threads do. The seam lives as long as the process (CARTA exits from its signal
    // handler without destroying its SessionManager; carta_volume::PrepareForExit there stops
    // the plugin's sends and work first).
    class Sink : public carta_volume::Sink {
    public:
        Sink(VolumeSeam* seam, uint32_t session_id) : _seam(seam), _session_id(session_id) {}

        void Send(rust::Slice<const uint8_t> bytes, bool binary, bool compress) const override {
            std::string message(reinterpret_cast<const char*>(bytes.data()), bytes.size());
            VolumeSeam* seam = _seam;
            uint32_t session_id = _session_id;
            seam->_loop->defer([seam, session_id, message = std::move(message), binary, compress]() {
                auto socket = seam->_sockets.find(session_id);
                auto session = seam->_sessions.find(session_id);
                if (socket == seam->_sockets.end() || session == seam->_sessions.end()) {
                    return;
                }
                socket->second->send(message, binary ? uWS::OpCode::BINARY : uWS::OpCode::TEXT, compress);
                Guarded("OnSent", [&] { session->second->OnSent(message.size(), socket->second->getBufferedAmount()); });
            });
        }

    private:
        VolumeSeam* _seam;
        uint32_t _session_id;
    };

    uWS::Loop* _loop;
    rust::Box<carta_volume::Plugin> _plugin;
    std::unordered_map<uint32_t, WSType*> _sockets;
    std::unordered_map<uint32_t, rust::Box<carta_volume::Session>> _sessions;
};

} // namespace example

#endif // CARTA_VOLUME_EXAMPLES_VOLUME_SEAM_H_
