// SPDX-License-Identifier: GPL-3.0-or-later
// The seam a uWebSockets host adds to serve carta-volume beside its own protocol: the calls
// below are what changes in CARTA's SessionManager (OnConnect, OnMessage, OnDrain,
// OnDisconnect) and, through SessionImages, in its Session (OnOpenFile, OnCloseFile). CARTA's
// messages are binary protobuf frames; the plugin's requests are JSON text frames, so a text
// frame other than CARTA's "PING" belongs to the plugin and every binary frame stays the host's.
// The plugin's replies are JSON text frames and binary frames that start with "CVOL"
// (docs/protocol.md), which a frontend tells apart from CARTA's by those four bytes.
//
// Drop-in: a template over the host's own WebSocket type (CARTA's
// `uWS::WebSocket<false, true, PerSocketData>`, whose user data has a `session_id`), so it
// defines no type of CARTA's; it is on carta_volume::plugin's include path, uWebSockets' App.h
// is the host's. Both of this repository's hosts run it (cpp/host/main.cc, and
// cpp/examples/carta_shaped_host.cc, which behaves like CARTA's backend), and CTest certifies
// them with the conformance suite; docs/integrating-with-carta.md walks through it.
//
// Safe by construction: deferred work holds the seam's state weakly and finds its socket by
// session id on the loop, so nothing is sent on a socket that closed, after OnLoopEnd, or after
// the seam is destroyed (which closes every session first). OnOpenFile and OnCloseFile may be
// called from any thread; the other calls come from the loop thread, in the socket's order.
// Every call into the plugin is guarded: an exception (a rust::Error) must not unwind through
// uSockets' C frames, which would terminate the host; it goes to the log hook instead.

#ifndef CARTA_VOLUME_VOLUME_SEAM_H_
#define CARTA_VOLUME_VOLUME_SEAM_H_

#include <App.h>

#include <cstdint>
#include <cstdio>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <string_view>
#include <unordered_map>
#include <utility>
#include <vector>

#include "carta_volume/plugin.h"
#include "carta_volume/session_images.h"

namespace carta_volume {

// `Loop` is uWS::Loop but for tests, which hand in one whose deferred work they run themselves.
template <typename WebSocket, typename Loop = uWS::Loop>
class VolumeSeam {
public:
    // Where the seam's own failures go (CARTA: spdlog::error); stderr when empty.
    using Log = std::function<void(const std::string& message)>;

    // In SessionManager's constructor's initializer list (rust::Box has no empty state), on the
    // loop thread: `_volume(uWS::Loop::get(), carta_volume::DefaultPluginConfig(folder))`.
    // Throws rust::Error naming the folder or the setting when the plugin cannot start.
    VolumeSeam(Loop* loop, const PluginConfig& config, Log log = {})
        : _plugin(NewPlugin(config)), _state(std::make_shared<State>(loop, std::move(log))) {}

    // Closes every session; deferred work still queued on the loop finds nothing to send to.
    ~VolumeSeam() {
        _state->End();
    }

    VolumeSeam(const VolumeSeam&) = delete;
    VolumeSeam& operator=(const VolumeSeam&) = delete;

    // SessionManager::OnConnect, after the host's session exists.
    void OnConnect(WebSocket* ws) {
        _state->Connect(*_plugin, ws);
    }

    // The handle the host's session keeps to register its images (Session::SetVolumeImages in
    // the guide), for the connection `session_id`.
    SessionImages Images(uint32_t session_id) const {
        return SessionImages(_state, session_id);
    }

    // In SessionManager::OnMessage's text branch, first: true when the frame was the plugin's
    // (a text frame other than "PING"); the host then updates its idle timestamp and returns.
    bool Claim(WebSocket* ws, std::string_view message, uWS::OpCode op_code) {
        if (op_code != uWS::OpCode::TEXT || message == "PING") {
            return false;
        }
        auto session = _state->SessionOf(ws->getUserData()->session_id);
        if (!session) {
            return false;
        }
        _state->Guarded("OnMessage", [&] {
            (*session)->OnMessage(rust::Slice<const uint8_t>(reinterpret_cast<const uint8_t*>(message.data()), message.size()), false);
        });
        return true;
    }

    // A host with no protocol of its own (the reference host) hands every frame to the plugin,
    // which answers PING with PONG and refuses a binary frame with an Error.
    void Forward(WebSocket* ws, std::string_view message, uWS::OpCode op_code) {
        if (auto session = _state->SessionOf(ws->getUserData()->session_id)) {
            _state->Guarded("OnMessage", [&] {
                (*session)->OnMessage(rust::Slice<const uint8_t>(reinterpret_cast<const uint8_t*>(message.data()), message.size()),
                    op_code == uWS::OpCode::BINARY);
            });
        }
    }

    // Any thread: the image the host opened under `file_id` is served until OnCloseFile.
    // Empty when registered, else why not.
    std::string OnOpenFile(uint32_t session_id, int32_t file_id, std::shared_ptr<HostImage> image) {
        return _state->OpenImage(session_id, file_id, std::move(image));
    }

    // Any thread: file_id -1 closes every image of the connection, as CARTA's CLOSE_FILE does.
    void OnCloseFile(uint32_t session_id, int32_t file_id) {
        _state->CloseImage(session_id, file_id);
    }

    // SessionManager::OnDrain.
    void OnDrain(WebSocket* ws) {
        if (auto session = _state->SessionOf(ws->getUserData()->session_id)) {
            _state->Guarded("OnDrain", [&] { (*session)->OnDrain(ws->getBufferedAmount()); });
        }
    }

    // First thing in SessionManager::OnDisconnect, before any early return (CARTA returns early
    // on close code 4003, before its own cleanup): the plugin's session closes, releasing its
    // images and ending its work.
    void OnDisconnect(WebSocket* ws) {
        _state->Disconnect(ws->getUserData()->session_id);
    }

    // Once the loop has returned from run(): nothing is deferred onto it from now on.
    void OnLoopEnd() {
        _state->EndLoop();
    }

private:
    using SharedSession = std::shared_ptr<rust::Box<Session>>;

    struct Connection {
        WebSocket* socket = nullptr;
        SharedSession session;
        std::set<int32_t> files;
    };

    // Everything deferred work and other threads reach, behind one mutex that is never held
    // while the plugin or a socket is called.
    class State : public ImageRegistry, public std::enable_shared_from_this<State> {
    public:
        State(Loop* loop, Log log) : _loop(loop), _log(std::move(log)) {}

        template <typename Call>
        std::string Guarded(const char* what, Call&& call) const {
            try {
                call();
                return {};
            } catch (const std::exception& error) {
                Report(std::string("carta-volume: ") + what + " failed: " + error.what());
                return error.what();
            }
        }

        void Report(const std::string& message) const {
            if (_log) {
                _log(message);
            } else {
                std::fprintf(stderr, "%s\n", message.c_str());
            }
        }

        void Connect(Plugin& plugin, WebSocket* ws) {
            uint32_t session_id = ws->getUserData()->session_id;
            auto sink = std::make_shared<LoopSink>(this->weak_from_this(), session_id);
            SharedSession session;
            Guarded("OpenSession", [&] { session = std::make_shared<rust::Box<Session>>(plugin.OpenSession(sink)); });
            if (!session) {
                return;
            }
            std::lock_guard<std::mutex> lock(_mutex);
            if (!_ended) {
                _connections[session_id] = Connection{ws, std::move(session), {}};
            }
        }

        SharedSession SessionOf(uint32_t session_id) {
            std::lock_guard<std::mutex> lock(_mutex);
            auto connection = _connections.find(session_id);
            return connection == _connections.end() ? nullptr : connection->second.session;
        }

        void Disconnect(uint32_t session_id) {
            SharedSession session;
            {
                std::lock_guard<std::mutex> lock(_mutex);
                auto connection = _connections.find(session_id);
                if (connection == _connections.end()) {
                    return;
                }
                session = std::move(connection->second.session);
                _connections.erase(connection);
            }
            Guarded("Close", [&] { (*session)->Close(); });
        }

        std::string OpenImage(uint32_t session_id, int32_t file_id, std::shared_ptr<HostImage> image) override {
            SharedSession session = SessionOf(session_id);
            if (!session) {
                return "no 3-D session for this connection";
            }
            std::string error = Guarded("RegisterImage", [&] { (*session)->RegisterImage(file_id, std::move(image)); });
            if (!error.empty()) {
                return error;
            }
            std::lock_guard<std::mutex> lock(_mutex);
            auto connection = _connections.find(session_id);
            if (connection == _connections.end() || connection->second.session != session) {
                // Closed meanwhile: the session's close released it, or refused it.
                return "the connection closed";
            }
            connection->second.files.insert(file_id);
            return {};
        }

        void CloseImage(uint32_t session_id, int32_t file_id) override {
            SharedSession session;
            std::vector<int32_t> released;
            {
                std::lock_guard<std::mutex> lock(_mutex);
                auto connection = _connections.find(session_id);
                if (connection == _connections.end()) {
                    return; // its close released them all
                }
                auto& files = connection->second.files;
                if (file_id == -1) {
                    released.assign(files.begin(), files.end());
                    files.clear();
                } else if (files.erase(file_id) > 0) {
                    released.push_back(file_id);
                }
                session = connection->second.session;
            }
            for (int32_t id : released) {
                Guarded("ReleaseImage", [&] { (*session)->ReleaseImage(id); });
            }
        }

        // From any thread: hands `message` to the loop, unless the loop or the seam has ended.
        void Defer(uint32_t session_id, std::string message, bool binary, bool compress) {
            std::lock_guard<std::mutex> lock(_mutex);
            if (_ended || !_loop) {
                return;
            }
            _loop->defer([state = this->weak_from_this(), session_id, message = std::move(message), binary, compress]() {
                if (auto live = state.lock()) {
                    live->Deliver(session_id, message, binary, compress);
                }
            });
        }

        void EndLoop() {
            std::lock_guard<std::mutex> lock(_mutex);
            _loop = nullptr;
        }

        void End() {
            std::unordered_map<uint32_t, Connection> connections;
            {
                std::lock_guard<std::mutex> lock(_mutex);
                _ended = true;
                _loop = nullptr;
                connections.swap(_connections);
            }
            for (auto& [id, connection] : connections) {
                Guarded("Close", [&] { (*connection.session)->Close(); });
            }
        }

    private:
        // On the loop thread.
        void Deliver(uint32_t session_id, const std::string& message, bool binary, bool compress) {
            WebSocket* socket = nullptr;
            SharedSession session;
            {
                std::lock_guard<std::mutex> lock(_mutex);
                auto connection = _connections.find(session_id);
                if (_ended || connection == _connections.end()) {
                    return; // the socket closed meanwhile: drop it
                }
                socket = connection->second.socket;
                session = connection->second.session;
            }
            socket->send(message, binary ? uWS::OpCode::BINARY : uWS::OpCode::TEXT, compress);
            Guarded("OnSent", [&] { (*session)->OnSent(message.size(), socket->getBufferedAmount()); });
        }

        std::mutex _mutex;
        Loop* _loop;
        bool _ended = false;
        std::unordered_map<uint32_t, Connection> _connections;
        Log _log;
    };

    // The plugin's replies, from its threads: copied and written on the loop, as CARTA's own
    // worker threads do. Holds the seam weakly (the plugin may keep a sink a little longer).
    class LoopSink : public carta_volume::Sink {
    public:
        LoopSink(std::weak_ptr<State> state, uint32_t session_id) : _state(std::move(state)), _session_id(session_id) {}

        void Send(rust::Slice<const uint8_t> bytes, bool binary, bool compress) const override {
            if (auto state = _state.lock()) {
                state->Defer(_session_id, std::string(reinterpret_cast<const char*>(bytes.data()), bytes.size()), binary, compress);
            }
        }

    private:
        std::weak_ptr<State> _state;
        uint32_t _session_id;
    };

    // Declared first, destroyed last: the sessions close before the plugin stops its workers.
    rust::Box<Plugin> _plugin;
    std::shared_ptr<State> _state;
};

} // namespace carta_volume

#endif // CARTA_VOLUME_VOLUME_SEAM_H_
