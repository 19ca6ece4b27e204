// SPDX-License-Identifier: GPL-3.0-or-later
// The seam a CARTA-like SessionManager adds to serve carta-volume beside its own protocol: the
// calls below are what changes in SessionManager's OnConnect, OnMessage, OnDrain and
// OnDisconnect, and in Session's OnOpenFile and OnCloseFile. CARTA's messages are binary
// protobuf frames; the plugin's requests are JSON text frames, so a text frame other than
// CARTA's "PING" belongs to the plugin and every binary frame stays CARTA's. The plugin's replies
// are JSON text frames and binary frames that start with "CVOL" (docs/protocol.md), which a
// frontend tells apart from CARTA's by those four bytes.
//
// Drop-in: the seam is a template over the host's own WebSocket type (CARTA's
// `uWS::WebSocket<false, true, PerSocketData>`, whose user data has a `session_id`), so it
// defines no type of CARTA's. It is on carta_volume::plugin's include path; uWebSockets' App.h
// is the host's. carta-shaped-host (cpp/examples/carta_shaped_host.cc) runs it inside a host
// that behaves like CARTA's backend, and CTest certifies it with the conformance suite;
// docs/integrating-with-carta.md walks through it.

#ifndef CARTA_VOLUME_VOLUME_SEAM_H_
#define CARTA_VOLUME_VOLUME_SEAM_H_

#include <App.h>

#include <cstdint>
#include <cstdio>
#include <exception>
#include <memory>
#include <set>
#include <string>
#include <string_view>
#include <unordered_map>

#include "carta_volume/plugin.h"

namespace carta_volume {

template <typename WebSocket>
class VolumeSeam {
    // Every call into the plugin from a uWS callback goes through this: an exception (a
    // `rust::Error`, which the plugin throws only for a host-side fault such as a socket it no
    // longer knows) must not unwind through uSockets' C frames, which would terminate the
    // backend. CARTA would log with spdlog::error instead of stderr. Returns what() when the
    // call threw, empty otherwise.
    template <typename Call>
    static std::string Guarded(const char* what, Call&& call) {
        try {
            call();
            return {};
        } catch (const std::exception& error) {
            std::fprintf(stderr, "carta-volume: %s failed: %s\n", what, error.what());
            return error.what();
        }
    }

public:
    // In SessionManager's constructor's initializer list (rust::Box has no empty state), on the
    // loop thread.
    VolumeSeam(uWS::Loop* loop, const PluginConfig& config) : _loop(loop), _plugin(NewPlugin(config)) {}

    // SessionManager::OnConnect, after the CARTA session exists.
    void OnConnect(WebSocket* ws) {
        uint32_t session_id = ws->getUserData()->session_id;
        _sockets[session_id] = ws;
        Guarded("OpenSession", [&] { _sessions.emplace(session_id, _plugin->OpenSession(std::make_shared<Sink>(this, session_id))); });
    }

    // At the top of SessionManager::OnMessage, after the session's UpdateLastMessageTimestamp
    // (a client that only uses the 3-D view is active too): true when the frame was the plugin's.
    bool Claim(WebSocket* ws, std::string_view message, uWS::OpCode op_code) {
        if (op_code != uWS::OpCode::TEXT || message == "PING") {
            return false;
        }
        auto session = _sessions.find(ws->getUserData()->session_id);
        if (session == _sessions.end()) {
            return false;
        }
        Guarded("OnMessage", [&] {
            session->second->OnMessage(rust::Slice<const uint8_t>(reinterpret_cast<const uint8_t*>(message.data()), message.size()), false);
        });
        return true;
    }

    // Session::OnOpenFile, once the image is open: requests naming `file_id` are served from
    // `image` until OnCloseFile. Empty when registered, else why not (for OPEN_FILE_ACK).
    std::string OnOpenFile(WebSocket* ws, int32_t file_id, std::shared_ptr<HostImage> image) {
        uint32_t session_id = ws->getUserData()->session_id;
        auto session = _sessions.find(session_id);
        if (session == _sessions.end()) {
            return "no 3-D session for this connection";
        }
        std::string error = Guarded("RegisterImage", [&] { session->second->RegisterImage(file_id, std::move(image)); });
        if (error.empty()) {
            _open_files[session_id].insert(file_id);
        }
        return error;
    }

    // Session::OnCloseFile: file_id -1 closes every image of the session, as CARTA's does.
    void OnCloseFile(WebSocket* ws, int32_t file_id) {
        uint32_t session_id = ws->getUserData()->session_id;
        auto session = _sessions.find(session_id);
        auto& open = _open_files[session_id];
        if (session != _sessions.end()) {
            for (int32_t id : file_id == -1 ? open : std::set<int32_t>{file_id}) {
                Guarded("ReleaseImage", [&] { session->second->ReleaseImage(id); });
            }
        }
        if (file_id == -1) {
            open.clear();
        } else {
            open.erase(file_id);
        }
    }

    // SessionManager::OnDrain.
    void OnDrain(WebSocket* ws) {
        auto session = _sessions.find(ws->getUserData()->session_id);
        if (session != _sessions.end()) {
            Guarded("OnDrain", [&] { session->second->OnDrain(ws->getBufferedAmount()); });
        }
    }

    // First thing in SessionManager::OnDisconnect, before any early return (CARTA returns early
    // on close code 4003, before its own cleanup): the plugin's session closes, releasing its
    // images and ending its work.
    void OnDisconnect(WebSocket* ws) {
        uint32_t session_id = ws->getUserData()->session_id;
        _sockets.erase(session_id);
        _open_files.erase(session_id);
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
    rust::Box<Plugin> _plugin;
    std::unordered_map<uint32_t, WebSocket*> _sockets;
    std::unordered_map<uint32_t, rust::Box<Session>> _sessions;
    std::unordered_map<uint32_t, std::set<int32_t>> _open_files;
};

} // namespace carta_volume

#endif // CARTA_VOLUME_VOLUME_SEAM_H_
