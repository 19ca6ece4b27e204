// SPDX-License-Identifier: GPL-3.0-or-later
// carta-volume-host: the reference C++ host. A uWebSockets server whose settings mirror CARTA's
// backend, built on the same seam CARTA adds (carta_volume/volume_seam.h): every frame goes to
// the carta-volume plugin and every reply comes back through the seam's deferral onto the loop.
// It holds no application logic.
//
//   carta-volume-host DIR [--host 127.0.0.1] [--port 9000] [--threads 0]
//
// Prints "serving DIR on ws://HOST:PORT" once listening; stops cleanly on SIGINT or SIGTERM.

#include <App.h>
#include <pthread.h>
#include <signal.h>

#include <charconv>
#include <chrono>
#include <climits>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <unordered_set>

#include "carta_volume/volume_seam.h"

namespace {

constexpr unsigned int kMaxPayloadLength = 256 * 1024 * 1024;
constexpr std::chrono::seconds kCloseGrace{2};

struct Options {
    std::string root;
    std::string host = "127.0.0.1";
    int port = 9000;
    size_t threads = 0;
    std::string cache_dir;
    long long estimate_above_bytes = -1; // the plugin's default
};

// Parses all of `text` as a decimal number within [min, max]; false for anything else ("9o00",
// "", "-1" where negatives are out of range, a number past the type), so a typo is a usage
// error instead of a port or thread count nobody asked for.
template <typename Number>
bool ParseNumber(const char* text, Number min, Number max, Number& out) {
    const char* end = text + std::char_traits<char>::length(text);
    Number value{};
    auto [rest, error] = std::from_chars(text, end, value);
    if (error != std::errc() || rest != end || value < min || value > max) {
        return false;
    }
    out = value;
    return true;
}

bool ParseOptions(int argc, char** argv, Options& options) {
    for (int i = 1; i < argc; ++i) {
        std::string argument = argv[i];
        bool has_value = i + 1 < argc;
        if (argument == "--host" && has_value) {
            options.host = argv[++i];
        } else if (argument == "--port" && has_value) {
            if (!ParseNumber(argv[++i], 0, 65535, options.port)) {
                return false;
            }
        } else if (argument == "--threads" && has_value) {
            if (!ParseNumber<size_t>(argv[++i], 0, SIZE_MAX, options.threads)) {
                return false;
            }
        } else if (argument == "--cache-dir" && has_value) {
            options.cache_dir = argv[++i];
        } else if (argument == "--estimate-above" && has_value) {
            if (!ParseNumber<long long>(argv[++i], 0, LLONG_MAX, options.estimate_above_bytes)) {
                return false;
            }
        } else if (!argument.empty() && argument[0] != '-' && options.root.empty()) {
            options.root = argument;
        } else {
            return false;
        }
    }
    return !options.root.empty();
}

// The event loop as the signal thread sees it: after the loop has ended nothing may defer onto
// it. (The plugin's replies go through the seam, which has its own.)
class LoopGate {
public:
    explicit LoopGate(uWS::Loop* loop) : _loop(loop) {}

    bool Defer(uWS::MoveOnlyFunction<void()>&& work) {
        std::lock_guard<std::mutex> guard(_mutex);
        if (!_loop) {
            return false;
        }
        _loop->defer(std::move(work));
        return true;
    }

    void Shut() {
        std::lock_guard<std::mutex> guard(_mutex);
        _loop = nullptr;
    }

private:
    std::mutex _mutex;
    uWS::Loop* _loop;
};

struct PerSocketData {
    uint32_t session_id = 0;
};
using WebSocket = uWS::WebSocket<false, true, PerSocketData>;
using Seam = carta_volume::VolumeSeam<WebSocket>;

// SIGINT and SIGTERM go to one thread of ours, which asks the loop to stop.
sigset_t BlockStopSignals() {
    sigset_t signals;
    sigemptyset(&signals);
    sigaddset(&signals, SIGINT);
    sigaddset(&signals, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &signals, nullptr);
    return signals;
}

void Report(const std::exception& error) {
    std::fprintf(stderr, "carta-volume-host: %s\n", error.what());
}

} // namespace

int main(int argc, char** argv) {
    Options options;
    if (!ParseOptions(argc, argv, options)) {
        std::fprintf(stderr,
            "usage: %s DIR [--host 127.0.0.1] [--port 9000] [--threads 0] [--cache-dir DIR] "
            "[--estimate-above BYTES]\n",
            argv[0]);
        return 2;
    }
    // Before the plugin starts its threads, so that they inherit the mask.
    sigset_t stop_signals = BlockStopSignals();

    char resolved[PATH_MAX];
    if (!realpath(options.root.c_str(), resolved)) {
        std::fprintf(stderr, "carta-volume-host: %s: no such folder\n", options.root.c_str());
        return 1;
    }
    const char* log_filter = std::getenv("CVOL_LOG");
    try {
        carta_volume::InitLogging(log_filter ? log_filter : "warn");
    } catch (const std::exception& error) {
        Report(error);
    }

    std::optional<Seam> seam;
    try {
        auto config = carta_volume::DefaultPluginConfig(resolved);
        config.worker_threads = options.threads;
        config.derived_cache_dir = options.cache_dir;
        if (options.estimate_above_bytes >= 0) {
            config.estimate_above_bytes = static_cast<uint64_t>(options.estimate_above_bytes);
        }
        // A dev server, like cvol serve: clients get the root's listing on connect.
        config.list_on_connect = true;
        seam.emplace(
            uWS::Loop::get(), config, [](const std::string& message) { std::fprintf(stderr, "carta-volume-host: %s\n", message.c_str()); });
    } catch (const std::exception& error) {
        Report(error);
        return 1;
    }

    auto gate = std::make_shared<LoopGate>(uWS::Loop::get());
    std::unordered_set<WebSocket*> open_sockets;
    us_listen_socket_t* listen_socket = nullptr;
    bool stopping = false;
    uint32_t next_session_id = 0;

    uWS::App app;
    uWS::App::WebSocketBehavior<PerSocketData> behavior;
    // As CARTA: a dedicated compressor per socket, large inbound messages, and no backpressure
    // limit, because the plugin paces its own sends by the buffered amount.
    behavior.compression = uWS::DEDICATED_COMPRESSOR_256KB;
    behavior.maxPayloadLength = kMaxPayloadLength;
    behavior.idleTimeout = 120;
    behavior.maxBackpressure = 0;
    behavior.closeOnBackpressureLimit = false;
    behavior.resetIdleTimeoutOnSend = false;
    behavior.sendPingsAutomatically = true;
    behavior.open = [&](WebSocket* ws) {
        if (stopping) {
            ws->end(1001, "the server is shutting down");
            return;
        }
        ws->getUserData()->session_id = ++next_session_id;
        open_sockets.insert(ws);
        seam->OnConnect(ws);
    };
    behavior.message = [&](WebSocket* ws, std::string_view message, uWS::OpCode op_code) { seam->Forward(ws, message, op_code); };
    behavior.drain = [&](WebSocket* ws) { seam->OnDrain(ws); };
    behavior.close = [&](WebSocket* ws, int /*code*/, std::string_view /*message*/) {
        open_sockets.erase(ws);
        seam->OnDisconnect(ws);
    };
    app.ws<PerSocketData>("/*", std::move(behavior));
    app.listen(options.host, options.port, [&](us_listen_socket_t* socket) { listen_socket = socket; });
    if (!listen_socket) {
        std::fprintf(stderr, "carta-volume-host: cannot listen on %s:%d\n", options.host.c_str(), options.port);
        return 1;
    }
    int port = us_socket_local_port(0, reinterpret_cast<us_socket_t*>(listen_socket));
    std::printf("serving %s on ws://%s:%d\n", resolved, options.host.c_str(), port);
    std::fflush(stdout);

    std::thread([stop_signals, gate, &app, &listen_socket, &open_sockets, &stopping]() {
        int signal = 0;
        sigwait(&stop_signals, &signal);
        gate->Defer([&]() {
            stopping = true;
            if (listen_socket) {
                us_listen_socket_close(0, listen_socket);
                listen_socket = nullptr;
            }
            // Ending a socket removes it from the set in the close handler.
            auto sockets = open_sockets;
            for (auto* ws : sockets) {
                ws->end(1001, "the server is shutting down");
            }
        });
        // A client that never answers the close frame (or reads nothing while its socket
        // holds unsent bytes) would keep the loop alive until its idle timeout: after a grace
        // period every socket still open is closed at once.
        std::this_thread::sleep_for(kCloseGrace);
        gate->Defer([&app]() { app.close(); });
    }).detach();

    app.run();
    // No one may defer onto the loop from here on; the seam closes its sessions and the plugin
    // stops their work.
    seam->OnLoopEnd();
    gate->Shut();
    seam.reset();
    return 0;
}
