// SPDX-License-Identifier: GPL-3.0-or-later
// carta-shaped-host: a test host that behaves like CARTA's backend wherever the plugin can tell,
// with the seam of carta_volume/volume_seam.h added the way docs/integrating-with-carta.md says:
// - binary frames are the host's own: one shorter than CARTA's 8-byte event header is dropped
//   silently, REGISTER_VIEWER is acknowledged; the plugin never sees any of them;
// - OPEN_FILE opens the image through casacore (a CASA image, MIRIAD, FITS), as CARTA's loaders
//   do, answers OPEN_FILE_ACK and registers the image with the plugin under the client's
//   file_id; CLOSE_FILE releases it (-1: all of the session's);
// - text "PING" is answered "PONG" by the host, as CARTA does;
// - the WebSocket upgrade is refused without the auth token (`token` in the URL query or the
//   `carta-auth-token` header), as CARTA's ValidateAuthToken does;
// - with --idle-timeout S, a connection with no message from its client for S seconds is
//   closed, as CARTA's --idle_timeout does; every message counts, the plugin's included;
// - the plugin runs with DefaultPluginConfig: nothing is sent until the client asks;
// - SIGINT (and SIGTERM) run a handler that calls exit(0), as CARTA's ExitBackend does, with
//   the one line the plugin asks for before it;
// - with --exit-timeout S, S seconds after the last session closes (and with --initial-timeout
//   S, S seconds after start without a session) SIGALRM runs CARTA's other exit path,
//   ExitNoSessions: exit(0) from the handler when no session is open, with the same line first.
// CTest runs the conformance suite against it (tests/CMakeLists.txt).
//
//   carta-shaped-host DIR [--host 127.0.0.1] [--port 3002] [--token TOKEN] [--threads 0]
//                         [--exit-timeout S] [--initial-timeout S] [--idle-timeout S]

#include <App.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <climits>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <unordered_set>
#include <vector>

#include "carta_volume/volume_seam.h"
#include "carta_wire.h"
#include "casacore_image.h"

namespace {

// CARTA's per-socket data and socket type (SessionManager.h).
struct PerSocketData {
    uint32_t session_id;
    std::string address;
    std::chrono::steady_clock::time_point last_message;
};
using WSType = uWS::WebSocket<false, true, PerSocketData>;
using Seam = carta_volume::VolumeSeam<WSType>;

std::string auth_token;
std::string top_level_folder;

// Whether a resolved path is the top-level folder or inside it (CARTA's default top level is
// "/": then every path is).
bool InTopLevel(const std::string& real) {
    std::string prefix = top_level_folder == "/" ? "/" : top_level_folder + "/";
    return real == top_level_folder || real.compare(0, prefix.size(), prefix) == 0;
}

// CARTA's ExitBackend, plus the plugin's line: no plugin work may be under way while exit()
// runs the libraries' exit handlers (Mesa's, LLVM's, libhdf5's).
// CARTA exits 0 either way; this host says when the plugin's work outlived the wait, so that
// the conformance suite's stop check fails then.
void ExitBackend(int /*signal*/) {
    bool quiet = carta_volume::PrepareForExit(10000);
    exit(quiet ? 0 : 3);
}

// CARTA's ExitNoSessions (SIGALRM, armed by --exit_timeout and --initial_timeout): exits when
// no session is open, the plugin stopped first as for ExitBackend. The plugin's threads block
// SIGALRM, so this never runs on one of them (it would wait for itself).
std::atomic<int> open_sessions{0};
unsigned int exit_timeout_s = 0;

void ExitNoSessions(int /*signal*/) {
    if (open_sessions.load() == 0) {
        bool quiet = carta_volume::PrepareForExit(10000);
        exit(quiet ? 0 : 3);
    }
}

bool ValidateAuthToken(uWS::HttpRequest* request) {
    if (auth_token.empty()) {
        return true;
    }
    return request->getHeader("carta-auth-token") == auth_token || request->getQuery("token") == auth_token;
}

// `relative` resolved under the top-level folder into `real`; empty when it exists inside it,
// else why not.
std::string InsideTopLevel(const std::string& relative, std::string& real) {
    char resolved[PATH_MAX];
    std::string path = top_level_folder + "/" + relative;
    if (!realpath(path.c_str(), resolved)) {
        return relative + ": no such file";
    }
    real = resolved;
    return InTopLevel(real) ? std::string() : relative + ": outside the top-level folder";
}

// The rule for every image an expression reads: it exists, and inside the top-level folder once
// links are followed.
bool ReadableInTopLevel(const std::string& path) {
    char resolved[PATH_MAX];
    return realpath(path.c_str(), resolved) && InTopLevel(resolved);
}

// OPEN_FILE: the image at DIRECTORY/FILE under the top-level folder (HDU `hdu` of a FITS file),
// or with lel_expr the image expression FILE over images in DIRECTORY, opened with casacore and
// registered under the client's file_id; why not, in OPEN_FILE_ACK's message, as CARTA does.
std::string OpenFile(Seam* seam, WSType* ws, const carta_wire::OpenFile& request) {
    std::shared_ptr<example::CasacoreImage> image;
    std::string relative = request.directory.empty() ? request.file : request.directory + "/" + request.file;
    if (request.file.empty()) {
        return relative + ": no such file";
    }
    std::string real;
    std::string refused = InsideTopLevel(request.lel_expr ? (request.directory.empty() ? "." : request.directory) : relative, real);
    if (!refused.empty()) {
        return refused;
    }
    try {
        image = request.lel_expr ? example::CasacoreImage::OpenExpression(request.file, real, ReadableInTopLevel)
                                 : example::CasacoreImage::OpenFile(real, relative, request.hdu);
    } catch (const std::exception& error) {
        return (request.lel_expr ? request.file : relative) + ": " + error.what();
    }
    refused = seam->OnOpenFile(ws, request.file_id, image);
    return refused.empty() ? refused : relative + ": " + refused;
}

// The host's own binary protocol, as far as a test can tell it apart from the plugin's.
void OnBinaryMessage(Seam* seam, WSType* ws, std::string_view message) {
    carta_wire::EventHeader head;
    if (!carta_wire::ReadHeader(message, head)) {
        return; // CARTA drops it without a word
    }
    std::string_view body = message.substr(sizeof(head));
    auto reply = [&](uint16_t type, const std::string& reply_body) {
        ws->send(carta_wire::Frame(type, head.request_id, reply_body), uWS::OpCode::BINARY);
    };
    switch (head.type) {
        case carta_wire::kRegisterViewer:
            reply(carta_wire::kRegisterViewerAck, {});
            break;
        case carta_wire::kOpenFile: {
            carta_wire::OpenFile request;
            std::string error = carta_wire::Decode(body, request) ? OpenFile(seam, ws, request) : "OPEN_FILE: a malformed message";
            reply(carta_wire::kOpenFileAck, carta_wire::OpenFileAck(error.empty(), request.file_id, error));
            break;
        }
        case carta_wire::kCloseFile: {
            int32_t file_id;
            if (carta_wire::DecodeCloseFile(body, file_id)) {
                seam->OnCloseFile(ws, file_id);
            }
            break;
        }
        default:
            break;
    }
}

// CARTA's idle check: a connection whose client sent nothing for --idle-timeout seconds is
// closed. The loop's one-second timer runs it.
std::unordered_set<WSType*> open_sockets;
std::chrono::seconds idle_timeout{0};

void CloseIdleSockets(us_timer_t* /*timer*/) {
    auto now = std::chrono::steady_clock::now();
    std::vector<WSType*> idle;
    for (WSType* ws : open_sockets) {
        if (now - ws->getUserData()->last_message >= idle_timeout) {
            idle.push_back(ws);
        }
    }
    for (WSType* ws : idle) {
        std::fprintf(stderr, "carta-shaped-host: session %u has been idle for %lld seconds. Disconnecting\n", ws->getUserData()->session_id,
            static_cast<long long>(idle_timeout.count()));
        ws->end(1000, "idle");
    }
}

} // namespace

int main(int argc, char** argv) {
    std::string root, host = "127.0.0.1";
    int port = 3002;
    size_t threads = 0;
    unsigned int initial_timeout_s = 0;
    unsigned long idle_timeout_s = 0;
    for (int i = 1; i < argc; ++i) {
        std::string argument = argv[i];
        bool has_value = i + 1 < argc;
        if (argument == "--host" && has_value) {
            host = argv[++i];
        } else if (argument == "--port" && has_value) {
            port = std::atoi(argv[++i]);
        } else if (argument == "--token" && has_value) {
            auth_token = argv[++i];
        } else if (argument == "--threads" && has_value) {
            threads = std::strtoul(argv[++i], nullptr, 10);
        } else if (argument == "--exit-timeout" && has_value) {
            exit_timeout_s = static_cast<unsigned int>(std::strtoul(argv[++i], nullptr, 10));
        } else if (argument == "--initial-timeout" && has_value) {
            initial_timeout_s = static_cast<unsigned int>(std::strtoul(argv[++i], nullptr, 10));
        } else if (argument == "--idle-timeout" && has_value) {
            idle_timeout_s = std::strtoul(argv[++i], nullptr, 10);
        } else if (!argument.empty() && argument[0] != '-' && root.empty()) {
            root = argument;
        } else {
            std::fprintf(stderr,
                "usage: %s DIR [--host H] [--port N] [--token TOKEN] [--threads N] [--exit-timeout S] "
                "[--initial-timeout S] [--idle-timeout S]\n",
                argv[0]);
            return 2;
        }
    }
    char resolved[PATH_MAX];
    if (root.empty() || !realpath(root.c_str(), resolved)) {
        std::fprintf(stderr, "carta-shaped-host: %s: no such folder\n", root.c_str());
        return 1;
    }
    top_level_folder = resolved;

    struct sigaction exit_handler {};
    exit_handler.sa_handler = ExitBackend;
    sigemptyset(&exit_handler.sa_mask);
    sigaction(SIGINT, &exit_handler, nullptr);
    sigaction(SIGTERM, &exit_handler, nullptr);
    struct sigaction no_sessions_handler {};
    no_sessions_handler.sa_handler = ExitNoSessions;
    sigemptyset(&no_sessions_handler.sa_mask);
    sigaction(SIGALRM, &no_sessions_handler, nullptr);

    auto config = carta_volume::DefaultPluginConfig(resolved);
    config.worker_threads = threads;
    // Lives as long as the process, as CARTA's SessionManager does.
    auto* seam = new Seam(uWS::Loop::get(), config);
    uint32_t session_number = 0;

    uWS::App app;
    uWS::App::WebSocketBehavior<PerSocketData> behavior;
    behavior.compression = uWS::DEDICATED_COMPRESSOR_256KB;
    behavior.maxPayloadLength = 256 * 1024 * 1024;
    behavior.maxBackpressure = 0;
    behavior.upgrade = [&](uWS::HttpResponse<false>* response, uWS::HttpRequest* request, us_socket_context_t* context) {
        if (!ValidateAuthToken(request)) {
            std::fprintf(stderr, "carta-shaped-host: incorrect or missing auth token; closing the connection\n");
            response->close();
            return;
        }
        auto key = request->getHeader("sec-websocket-key");
        auto protocol = request->getHeader("sec-websocket-protocol");
        auto extensions = request->getHeader("sec-websocket-extensions");
        response->template upgrade<PerSocketData>(
            {++session_number, "127.0.0.1", std::chrono::steady_clock::now()}, key, protocol, extensions, context);
    };
    behavior.open = [seam](WSType* ws) {
        ++open_sessions;
        open_sockets.insert(ws);
        seam->OnConnect(ws);
    };
    behavior.message = [seam](WSType* ws, std::string_view message, uWS::OpCode op_code) {
        // CARTA's UpdateLastMessageTimestamp, before the seam: the plugin's messages are the
        // client's activity too.
        ws->getUserData()->last_message = std::chrono::steady_clock::now();
        if (seam->Claim(ws, message, op_code)) {
            return;
        }
        if (op_code == uWS::OpCode::BINARY) {
            OnBinaryMessage(seam, ws, message);
        } else if (message == "PING") {
            ws->send("PONG", uWS::OpCode::TEXT);
        }
    };
    behavior.drain = [seam](WSType* ws) { seam->OnDrain(ws); };
    behavior.close = [seam](WSType* ws, int /*code*/, std::string_view /*message*/) {
        // Close first, before anything that could return early (CARTA returns early on close
        // code 4003, before its own cleanup).
        seam->OnDisconnect(ws);
        open_sockets.erase(ws);
        if (--open_sessions == 0 && exit_timeout_s > 0) {
            alarm(exit_timeout_s);
        }
    };
    app.ws<PerSocketData>("/*", std::move(behavior));

    bool listening = false;
    app.listen(host, port, [&](us_listen_socket_t* socket) {
        if (socket) {
            listening = true;
            port = us_socket_local_port(0, reinterpret_cast<us_socket_t*>(socket));
        }
    });
    if (!listening) {
        std::fprintf(stderr, "carta-shaped-host: cannot listen on %s:%d\n", host.c_str(), port);
        return 1;
    }
    std::printf("serving %s on ws://%s:%d\n", resolved, host.c_str(), port);
    std::fflush(stdout);
    if (initial_timeout_s > 0) {
        alarm(initial_timeout_s);
    }
    if (idle_timeout_s > 0) {
        idle_timeout = std::chrono::seconds(idle_timeout_s);
        us_timer_t* timer = us_create_timer(reinterpret_cast<us_loop_t*>(uWS::Loop::get()), 0, 0);
        us_timer_set(timer, CloseIdleSockets, 1000, 1000);
    }
    app.run();
    return 0;
}
